#!/usr/bin/env bash
# The held-out board (results/heldout/, docs/leaderboard.md "Held-out"): the three bundled
# families' test splits (24 draws each) and the first 8 draws of each train split (the
# generalisation gap's train side), seeds 0-4; the hand-written rows zero, qp, qp_observer and
# qp_aware; one row per algorithm of the generalists' campaign (results/families: iiwa seeds 0-4,
# Panda 0-2; evaluation seed k on run k mod the robot's runs); and "ppo:fixed-set", the
# from-scratch PPO of the version-4 campaign on its fixed scenarios (results/training; seed 0 of
# it was the model zoo's before the generalists), the row the generalists are compared against.
# Resumable, episode by episode: run it again and it runs only the episodes it lacks; a row added
# to it runs only its own.
set -euo pipefail
cd "$(dirname "$0")/.."
train_sample() { for s in $(seq 1000 1007); do printf '%s:%s ' "$1" "$s"; done; }
FIXED=$(ls -d results/training/ppo_*_s[0-9]* | sort | paste -sd, -)
coop-marl leaderboard --out "${1:-results/heldout}" --jobs 2 --seeds 0 1 2 3 4 --runs results/families \
    --scenarios nominal:test channel:test faults:test $(train_sample nominal) $(train_sample channel) $(train_sample faults) \
    --policies zero qp qp_observer qp_aware "ppo:fixed-set=$FIXED" "${@:2}"
