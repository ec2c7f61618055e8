#!/usr/bin/env bash
# The learned send gate's campaign (docs/network.md, "The trade-off"): gate_mappo on the channel
# family's train split (iiwa), training seeds 0-4 at each message cost, into OUT/cost<C>/ (two
# lanes of trainings side by side); then the trade-off board:
#   python scripts/talk_board.py --gates OUT --out results/talk
# Resumable: run it again and every run continues from its last save.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-results/gate}
run() { coop-marl train --scenarios channel:train@iiwa --algorithms gate_mappo --seeds "${@:2}" --out "$OUT/cost$1" \
          --set message_cost="$1" --no-progress --learn-threads 1 >> "$OUT/cost$1.log" 2>&1; }
mkdir -p "$OUT"
(run 0.02 0 1 2 3 4 && run 0.5 0 1) &
(run 0.1 0 1 2 3 4 && run 0.5 2 3 4) &
wait
