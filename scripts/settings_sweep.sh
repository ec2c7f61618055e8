#!/usr/bin/env bash
# The learning-settings sweep of docs/performance.md ("Less learning per sample: what it costs"):
# residual PPO and PPO from scratch on ring4 with the hyper-parameter file's setting and three
# cheaper ones (a narrower network, fewer epochs, both a narrower network and larger minibatches),
# five training seeds each at the file's 400k agent-steps, two settings side by side; then one board
# over all of them (evaluation seed k on the run of seed k). Usage: bash scripts/settings_sweep.sh OUT
set -euo pipefail
OUT=${1:?give the folder of the sweep}
COMMON="--scenarios ring4 --algorithms residual_ppo ppo --seeds 0 1 2 3 4 --steps 400000 --learn-threads 1 --no-progress"
run() { coop-marl train $COMMON --out "$OUT/$1" --set workers=0 "${@:2}" > "$OUT/$1.log" 2>&1; }
mkdir -p "$OUT"
(run file && run ep3 n_epochs=3) &
(run lean "net_arch=[64, 64]" batch_size=1024 && run net64 "net_arch=[64, 64]") &
wait
rows() { ls -d "$OUT/$1"/"$2"_ring4_s* | paste -sd, -; }
POLICIES="qp_observer qp zero"
for s in file net64 ep3 lean; do
  POLICIES="$POLICIES residual_ppo:$s=$(rows $s residual_ppo) ppo:$s=$(rows $s ppo)"
done
coop-marl leaderboard --scenarios ring4 --policies $POLICIES --seeds 0 1 2 3 4 --out "$OUT/board" --jobs 2 --no-progress
