"""Training throughput on ring4 (residual PPO, or ``--algorithm``) for a few settings, measured in one run.

    python scripts/training_sweep.py [--steps 30000] [--algorithm residual_ppo] [--only LABEL ...]

Each setting trains ``--steps`` agent-steps with ``coop-marl train``'s code (hyper-parameter
file values, one of them changed) and reports agent-steps/s, split into collection and
learning, as a ratio to the file's own setting measured in the same run (machines here differ
by 2× from day to day: only the ratios mean something).
"""

from __future__ import annotations

import argparse
import json
import tempfile

from coop_marl.learning.train import RunSpec, train

#: (label, hyper-parameters changed, torch threads while learning; None: train()'s default)
SETTINGS = [
    ("the file's setting", {}, None),
    ("workers 0 (copies in the training process)", {"workers": 0}, None),
    ("workers 2 (three shares of the copies)", {"workers": 2}, None),
    ("learning on 1 thread", {}, 1),
    ("4 copies", {"num_envs": 4}, None),
    ("16 copies", {"num_envs": 16}, None),
    ("n_steps 128", {"n_steps": 128}, None),
    ("n_steps 512", {"n_steps": 512}, None),
    ("batch 256", {"batch_size": 256}, None),
    ("batch 1024", {"batch_size": 1024}, None),
    ("batch 4096", {"batch_size": 4096}, None),
    ("3 epochs", {"n_epochs": 3}, None),
    ("net [64, 64]", {"net_arch": [64, 64]}, None),
    ("net [64, 64], batch 1024 (lean)", {"net_arch": [64, 64], "batch_size": 1024}, None),
    ("lean, 3 epochs (lean3)", {"net_arch": [64, 64], "batch_size": 1024, "n_epochs": 3}, None),
    ("the file's setting again", {}, None),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=30_000, help="agent-steps per setting (default: %(default)s)")
    parser.add_argument("--algorithm", default="residual_ppo", help="residual_ppo (default) or another of coop-marl train's")
    parser.add_argument("--only", nargs="*", default=None, help="only the settings whose label contains one of these")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as out:
        chosen = [x for x in SETTINGS if args.only is None or x is SETTINGS[0] or any(o in x[0] for o in args.only)]
        for k, (label, change, threads) in enumerate(chosen):
            spec = RunSpec.make(args.algorithm, ["ring4"], seed=k, total_steps=args.steps, save_every=10**9, **change)
            run = train(spec, out, progress=False, learn_threads=threads, resume=False)
            c = json.loads((run / "config.json").read_text())
            rows.append((label, c["agent_steps_per_second"], c["collection_agent_steps_per_second"], c["learning_share"]))
    ref = rows[0][1]
    print(f"| setting (ring4, {args.algorithm}) | agent-steps/s | / file's | collection only | learning share |")
    print("|---|---:|---:|---:|---:|")
    for label, rate, coll, share in rows:
        print(f"| {label} | {rate:,.0f} | {rate / ref:.2f} | {coll:,.0f} | {share:.0%} |")


if __name__ == "__main__":
    main()
