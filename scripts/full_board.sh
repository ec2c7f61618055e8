#!/usr/bin/env bash
# The committed full board (results/full/, docs/leaderboard.md): every scenario tagged benchmark,
# seeds 0-4; the hand-written rows; one row per algorithm of the version-4 campaign over its
# training seeds (results/training: iiwa seeds 0-4, Panda 0-2; evaluation seed k on run k mod the
# robot's runs); the challenge tier's MAPPO specialist (results/training/challenge, seeds 0-4); and the
# learned send gate at the file's message cost (results/gate/cost0.02, training seeds 0-4; iiwa only).
# Resumable: run it again after an interruption and it runs only the episodes it lacks.
set -euo pipefail
cd "$(dirname "$0")/.."
SPECIALIST=$(ls -d results/training/challenge/*_s[0-9]* | sort | paste -sd, -)
GATE=$(ls -d results/gate/cost0.02/*_s[0-9]* | sort | paste -sd, -)
coop-marl leaderboard --out "${1:-results/full}" --jobs 2 --seeds 0 1 2 3 4 --runs results/training \
    --policies qp qp_observer qp_aware qp_event qp_minnorm qp_central zero random \
    "residual_mappo_observer:challenge=$SPECIALIST" "gate_mappo=$GATE" "${@:2}"
