#!/usr/bin/env bash
# Residual PPO training on ring4 with the hyper-parameter file's settings at this checkout and at
# an older revision, alternated over three rounds after a warm-up round in one sitting: agent-steps/s (all, and
# collection alone) and the sum of every final parameter, actor's and critic's (equal when the learning is the same).
#
#   bash scripts/training_against.sh 097ba9d          # 81,920 agent-steps a run, some 4 minutes here
#   bash scripts/training_against.sh 097ba9d 204800   # a longer budget
set -euo pipefail
rev=${1:?give the older revision, e.g. 097ba9d}
steps=${2:-81920}  # past the critic's warm-up (50,000): the actor learns too
here=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
git -C "$here" worktree add -f -q "$work/old" "$rev"
trap 'git -C "$here" worktree remove --force "$work/old"; rm -rf "$work"' EXIT
for round in 0 1 2 3; do  # round 0 warms both up (the older tree's compiled kernels are cached then)
  for code in old new; do
    src=$here; [ "$code" = old ] && src=$work/old
    (cd "$work" && PYTHONPATH=$src python -m coop_marl.cli train --algorithms residual_ppo --scenarios ring4 --seeds 0 \
      --steps "$steps" --out "$work/${code}_$round" --no-progress > "$work/${code}_$round.log" 2>&1)
    python - "$work/${code}_$round" "$code" "$round" <<'PY'
import glob, io, json, sys, zipfile

import torch

run, code, rnd = sys.argv[1:]
cfg = json.load(open(glob.glob(f"{run}/*/config.json")[0]))
with zipfile.ZipFile(glob.glob(f"{run}/*/model.zip")[0]) as z:  # every parameter, the actor's and the critic's
    state = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
weights = sum(float(v.double().sum()) for v in state.values())
print(f"{code} round {rnd}{' (warm-up)' if rnd == '0' else ''}: {cfg['agent_steps_per_second']:,.0f} agent-steps/s, collection "
      f"{cfg['collection_agent_steps_per_second']:,.0f}; the parameters' sum {weights!r} after {cfg['agent_steps']:,} agent-steps")
PY
  done
done
