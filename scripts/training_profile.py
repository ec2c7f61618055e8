"""Where residual PPO's training time goes on ring4, with the copies stepped in the training
process (``workers = 0``, so that one profile sees the env, SB3 and torch together).

    python scripts/training_profile.py [--algorithm residual_ppo] [--steps 60000]

Prints the share of the wall time of: the vector env's step (env, QP, projection), SB3's
collection loop around it (policy forward, tensors, rollout buffer, callbacks), and the learning
phase (PPO's epochs), from cProfile's cumulative times of the functions named below.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile

from coop_marl.learning.train import RunSpec, train

#: (label, (file suffix, function name)) of the parts reported, cumulative time
PARTS = [
    ("collect_rollouts (SB3's collection loop, all of it)", ("on_policy_algorithm.py", "collect_rollouts")),
    ("  vector env step (env, QP, projection; ours)", ("vector.py", "step_wait")),
    ("  policy forward (torch)", ("policies.py", "forward")),
    ("  observations to tensors", ("utils.py", "obs_as_tensor")),
    ("  rollout buffer add", ("buffers.py", "add")),
    ("  returns and advantages", ("buffers.py", "compute_returns_and_advantage")),
    ("learning (PPO.train: the epochs)", ("ppo.py", "train")),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algorithm", default="residual_ppo")
    parser.add_argument("--steps", type=int, default=60_000)
    args = parser.parse_args()
    spec = RunSpec.make(args.algorithm, ["ring4"], seed=0, total_steps=args.steps, save_every=10**9, workers=0)
    profile = cProfile.Profile()
    with tempfile.TemporaryDirectory() as out:
        profile.enable()
        train(spec, out, progress=False, resume=False)
        profile.disable()
    stats = pstats.Stats(profile).stats
    total = max(ct for (_, _, _, ct, _) in stats.values())
    print(f"{args.algorithm}, ring4, {args.steps:,} agent-steps, workers 0: {total:.1f} s in train()")
    for label, (suffix, name) in PARTS:
        spent = sum(v[3] for (path, _, fn), v in stats.items() if fn == name and path.endswith(suffix))
        print(f"{label:55s} {spent:7.1f} s  {spent / total:6.1%}")


if __name__ == "__main__":
    main()
