"""Training throughput of residual PPO on ring4 for a few settings, measured in one run.

    python scripts/training_sweep.py [--steps 30000]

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
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=30_000, help="agent-steps per setting (default: %(default)s)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as out:
        for k, (label, change, threads) in enumerate(SETTINGS):
            spec = RunSpec.make("residual_ppo", ["ring4"], seed=k, total_steps=args.steps, save_every=10**9, **change)
            run = train(spec, out, progress=False, learn_threads=threads, resume=False)
            c = json.loads((run / "config.json").read_text())
            rows.append((label, c["agent_steps_per_second"], c["collection_agent_steps_per_second"], c["learning_share"]))
    ref = rows[0][1]
    print("| setting (ring4, residual_ppo) | agent-steps/s | / file's | collection only | learning share |")
    print("|---|---:|---:|---:|---:|")
    for label, rate, coll, share in rows:
        print(f"| {label} | {rate:,.0f} | {rate / ref:.2f} | {coll:,.0f} | {share:.0%} |")


if __name__ == "__main__":
    main()
