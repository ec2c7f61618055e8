#!/usr/bin/env bash
# The hard tier's board: the medium family's test split (24 draws) under the hand-written rows, the
# privileged ceiling and the zero anchor, seeds 0 1 2 (results/hard/medium/). A board grown by seeds
# resumes from its episodes.jsonl.
set -euo pipefail
cd "$(dirname "$0")/.."
coop-marl leaderboard --scenarios medium:test --policies qp qp_observer qp_event qp_aware qp_privileged zero \
  --seeds ${SEEDS:-0 1 2} --no-progress --out results/hard/medium "$@"
