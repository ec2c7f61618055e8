#!/usr/bin/env bash
# The challenge-tier sweep of docs/learning.md: MAPPO (residual on qp_observer, joint space) trained
# on the challenge tier alone, one seed per setting, two runs side by side; then one board over
# them (evaluation seeds 0-4 of the one training seed). Usage: bash scripts/challenge_sweep.sh OUT
set -euo pipefail
OUT=${1:?give the folder of the sweep}
TIER="crossing4 lossy6 sparse6 late6"
COMMON="--scenarios $TIER --mix --algorithms residual_mappo_observer --seeds 0 --steps 400000 --learn-threads 1 --no-progress"
run() { coop-marl train $COMMON --out "$OUT/$1" --set workers=0 num_envs=8 save_every=100000 "${@:2}" > "$OUT/$1.log" 2>&1; }
mkdir -p "$OUT"
(run A && run C w_error=0.1 learning_rate=0.001 && run E w_error=0.1 log_std_init=-2) &
(run B w_error=0.1 && run D w_error=0.1 scale=0.5 && run F error_form=linear w_error=1.0 action_penalty=0.0) &
wait
POLICIES="qp_observer qp_aware zero"
for s in A B C D E F; do
  POLICIES="$POLICIES residual_mappo_observer=$(ls -d "$OUT"/$s/*/ | head -1)"
done
coop-marl leaderboard --scenarios $TIER --policies $POLICIES --seeds 0 1 2 3 4 --out "$OUT/board" --jobs 2 --no-progress
