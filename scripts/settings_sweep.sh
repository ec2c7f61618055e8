#!/usr/bin/env bash
# The learning-settings sweep of docs/performance.md ("Less learning per sample: what it costs"),
# five training seeds per setting, two settings side by side, then one board over all of them
# (evaluation seed k on the run of seed k). Usage: bash scripts/settings_sweep.sh OUT [ring4|mix|panda]
#   ring4: residual PPO and PPO from scratch on ring4 at the file's 400k agent-steps, with the
#          hyper-parameter file's setting (file) and three cheaper ones: n_epochs 3 (ep3), a
#          [64, 64] network (net64), and that network with minibatches of 1024 (lean);
#   mix:   residual PPO on the model zoo's nine training scenarios as one run (--mix) at the
#          file's 1M agent-steps: file, lean, and lean with n_epochs 3 (lean3);
#   panda: residual PPO on panda4 at the file's 1M agent-steps, three training seeds (the zoo's
#          campaign has three Panda seeds), file and lean3; the board runs seeds 0-5 (k mod 3).
set -euo pipefail
OUT=${1:?give the folder of the sweep}
WHAT=${2:-ring4}
mkdir -p "$OUT"
if [ "$WHAT" = ring4 ]; then
  SCENARIOS="ring4"
  COMMON="--scenarios ring4 --algorithms residual_ppo ppo --seeds 0 1 2 3 4 --steps 400000 --learn-threads 1 --no-progress"
  SAVES=100000
elif [ "$WHAT" = mix ]; then
  SCENARIOS="ring4 star6 grid9 obstacles6 mismatch4 crossing4 lossy6 sparse6 late6"
  COMMON="--scenarios $SCENARIOS --mix --algorithms residual_ppo --seeds 0 1 2 3 4 --learn-threads 1 --no-progress"
  SAVES=500000  # fewer evaluations of nine scenarios (saves change no transition)
elif [ "$WHAT" = panda ]; then
  SCENARIOS="panda4"
  COMMON="--scenarios panda4 --algorithms residual_ppo --seeds 0 1 2 --learn-threads 1 --no-progress"
  SAVES=100000
else
  echo "settings_sweep.sh: $WHAT: expected ring4, mix or panda" >&2
  exit 2
fi
run() { coop-marl train $COMMON --out "$OUT/$1" --set workers=0 save_every=$SAVES "${@:2}" > "$OUT/$1.log" 2>&1; }
if [ "$WHAT" = ring4 ]; then
  (run file && run ep3 n_epochs=3) &
  (run lean "net_arch=[64, 64]" batch_size=1024 && run net64 "net_arch=[64, 64]") &
  wait
  SETTINGS="file net64 ep3 lean"
  ALGORITHMS="residual_ppo ppo"
elif [ "$WHAT" = mix ]; then
  (run file && run lean3 "net_arch=[64, 64]" batch_size=1024 n_epochs=3) &
  run lean "net_arch=[64, 64]" batch_size=1024 &
  wait
  SETTINGS="file lean lean3"
  ALGORITHMS="residual_ppo"
else
  run file &
  run lean3 "net_arch=[64, 64]" batch_size=1024 n_epochs=3 &
  wait
  SETTINGS="file lean3"
  ALGORITHMS="residual_ppo"
fi
SEEDS="0 1 2 3 4"
[ "$WHAT" = panda ] && SEEDS="0 1 2 3 4 5"
POLICIES="qp_observer qp zero"
for s in $SETTINGS; do
  for a in $ALGORITHMS; do
    POLICIES="$POLICIES $a:$s=$(ls -d "$OUT/$s/${a}_"*_s* | paste -sd, -)"
  done
done
coop-marl leaderboard --scenarios $SCENARIOS --policies $POLICIES --seeds $SEEDS --out "$OUT/board" --jobs 2 --no-progress
