#!/usr/bin/env bash
# The held-out generalists: every zoo algorithm on the nominal, channel and faults train splits
# (one generalist per robot: iiwa seeds 0-4, Panda seeds 0-2), into results/families/. Resumable:
# run it again and every run continues from its last save. Then the board on the test splits:
#   coop-marl leaderboard --scenarios nominal:test channel:test faults:test nominal:train channel:train faults:train \
#       --runs results/families --out results/heldout --jobs 2
set -euo pipefail
cd "$(dirname "$0")/.."
# Arguments: the output folder, then the algorithms (default: every zoo algorithm); two processes
# with disjoint algorithms train side by side.
out=${1:-results/families}
shift || true
algos=${*:-residual_ppo_observer ppo residual_ppo residual_mappo_observer}
for algo in $algos; do
  coop-marl train --scenarios nominal:train@iiwa channel:train@iiwa faults:train@iiwa --mix --algorithms "$algo" \
    --seeds 0 1 2 3 4 --out "$out" --no-progress --learn-threads 1
  coop-marl train --scenarios nominal:train@panda channel:train@panda faults:train@panda --mix --algorithms "$algo" \
    --seeds 0 1 2 --out "$out" --no-progress --learn-threads 1
done
