"""Residual PPO on the patent's QP: parameter-shared SB3 PPO over all arms of several scenario
copies (``coop_marl.vector_env``), learning a correction a ∈ [−1, 1]^m with u = Π(u_qp + α·a⊙θ̇_max).

    python baselines/residual_ppo.py --scenario mismatch4 --total-steps 200000 --out runs

The same run as ``coop-marl train --algorithms residual_ppo --scenarios mismatch4`` (which also
trains several scenarios, seeds and algorithms, or a mix); hyper-parameters default to the
package's ``coop_marl/learning/hyperparams.toml``. Writes ``<out>/<run name>/`` with the
data-only checkpoint (``policy.json``, ``policy.safetensors``) that evaluation reads, SB3's
``model.zip`` and ``config.json`` for resuming, and the learning curve (``curve.csv``,
``curve.png``); evaluate with ``coop-marl leaderboard --policies qp residual_ppo=<out>/<run name>``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from coop_marl.errors import CoopMarlError
from coop_marl.learning.algorithms import get
from coop_marl.learning.train import RunSpec, hyperparameters, train

ALGORITHM = {"qp": "residual_ppo", "qp_observer": "residual_ppo_observer"}
HELP = {
    "total_steps": "agent-steps (each vector step counts every arm of every copy)",
    "num_envs": "scenario copies stepped together (× arms = SB3 envs)",
    "workers": "worker processes for the copies (0: all in this process)",
    "n_steps": "steps per SB3 env per rollout", "batch_size": "minibatch size", "n_epochs": "epochs per rollout",
    "learning_rate": "Adam step size", "gamma": "discount", "gae_lambda": "GAE λ",
    "log_std_init": "initial log standard deviation of the Gaussian policy",
    "net_arch": "hidden widths of actor and critic, comma-separated",
    "scale": "α: the residual's reach as a fraction of the velocity limits",
    "save_every": "agent-steps between resumable saves",
}


def parse(argv=None, algorithm: str | None = None) -> argparse.Namespace:
    doc = sys.modules["__main__"].__doc__ if algorithm else __doc__
    parser = argparse.ArgumentParser(description=" ".join((doc or __doc__).split("\n\n")[0].split()).replace("``", ""))
    parser.add_argument("--scenario", default="ring4", help="bundled name or TOML path (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="training seed (default: %(default)s)")
    parser.add_argument("--out", default="runs", help="output folder (default: %(default)s)")
    if algorithm is None:
        parser.add_argument("--base", choices=list(ALGORITHM), default="qp",
                            help="the residual's QP: qp (the patent's) or qp_observer (with the reference observer) (default: %(default)s)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True, help="progress bar on stderr")
    parser.add_argument("--restart", action="store_true", help="train afresh instead of resuming a saved run")
    _, defaults = hyperparameters(algorithm or "residual_ppo", "")
    for key, kind in get(algorithm or "residual_ppo").all_keys.items():
        parse_value = (lambda v: [int(x) for x in v.split(",")]) if kind is list else kind
        shown = ",".join(map(str, defaults[key])) if kind is list else defaults[key]
        parser.add_argument("--" + key.replace("_", "-"), type=parse_value, default=None,
                            help=f"{HELP.get(key, 'see hyperparams.toml')} (default: {shown}, from the hyper-parameter file)")
    args = parser.parse_args(argv)
    args.algorithm = algorithm or ALGORITHM[args.base]
    return args


def run(args: argparse.Namespace):
    overrides = {k: getattr(args, k) for k in get(args.algorithm).all_keys if getattr(args, k) is not None}
    spec = RunSpec.make(args.algorithm, [args.scenario], args.seed, **overrides)
    return train(spec, args.out, resume=not args.restart, progress=args.progress)


def main(algorithm: str | None = None, argv: list[str] | None = None) -> int:
    """Train; a bad value is one line on stderr naming it (as ``coop-marl train`` says it) and exit 2."""
    args = parse(argv, algorithm=algorithm)
    try:
        folder = run(args)
    except CoopMarlError as e:
        print(f"{Path(sys.argv[0]).name}: {e}", file=sys.stderr)
        return 2
    config = json.loads((folder / "config.json").read_text())
    print(json.dumps({k: v for k, v in config.items() if k != "hyperparams"}, indent=1))
    print(f"checkpoint: {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
