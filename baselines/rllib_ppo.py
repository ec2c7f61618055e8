"""RLlib PPO on any scenario, one policy shared by every arm, on Ray (the ``ray`` extra).

    python baselines/rllib_ppo.py --scenario ring4 --iterations 20 --env-runners 2 --out runs
    python baselines/rllib_ppo.py --address auto ...          # on a running Ray cluster

The env is ``ResidualWrapper(parallel_env(scenario))`` (``--mode residual``: u = Π(u_qp + α·a⊙θ̇_max))
or PPO from scratch through the same projection (``--mode scratch``), exposed to RLlib by its
``ParallelPettingZooEnv`` wrapper; env runners are Ray workers. The checkpoint loads with
``coop_marl.policies.make("rllib", env, path=...)`` for the leaderboard.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

from coop_marl.learning.envs import SHARED_POLICY as POLICY_ID


@dataclass
class Args:
    """Training arguments (every field is a ``--flag``)."""

    scenario: str = "ring4"
    mode: str = "residual"  # "residual" or "scratch"
    scale: float = 0.2
    iterations: int = 10  # RLlib training iterations
    batch_size: int = 2000  # agent-steps per iteration
    minibatch_size: int = 256
    epochs: int = 4
    lr: float = 3e-4
    env_runners: int = 2  # Ray worker processes collecting samples
    seed: int = 0
    out: str = "runs"
    address: str = ""  # Ray cluster address ("" = start a local runtime)

    @property
    def run_name(self) -> str:
        """The run folder's name, as Windows, macOS and Linux all hold it (a family split's ``:``)."""
        from coop_marl.argtypes import portable_name

        return portable_name(f"rllib_{self.mode}_{Path(self.scenario).stem}", 120) + f"_s{self.seed}"


def build_config(args: Args):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    # Both live in the package so that Ray workers can import them.
    from coop_marl.learning.envs import rllib_env_creator, shared_policy

    register_env("coop_marl", rllib_env_creator)
    return (
        PPOConfig()
        .environment("coop_marl", env_config={"scenario": args.scenario, "mode": args.mode, "scale": args.scale})
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=shared_policy)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY_ID: RLModuleSpec()}))
        .env_runners(num_env_runners=args.env_runners, num_cpus_per_env_runner=1)
        .training(train_batch_size_per_learner=args.batch_size, minibatch_size=args.minibatch_size,
                  num_epochs=args.epochs, lr=args.lr)
        .debugging(seed=args.seed)
    )


def train(args: Args) -> Path:
    import ray

    ray.init(address=args.address or None, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    try:
        algo = build_config(args).build_algo()
        t0 = time.perf_counter()
        steps = 0
        for _ in range(args.iterations):
            result = algo.train()
            steps = result.get("num_env_steps_sampled_lifetime", steps)
        elapsed = time.perf_counter() - t0
        run = (Path(args.out) / args.run_name).resolve()
        algo.save_to_path(str(run))
        config = {"algorithm": "rllib_ppo", "mode": args.mode, "scale": args.scale, "scenario": args.scenario,
                  "policy_id": POLICY_ID, "args": dataclasses.asdict(args), "train_seconds": elapsed,
                  "iterations": args.iterations}
        (run / "coop_marl.json").write_text(json.dumps(config, indent=1), encoding="utf-8")
        algo.stop()
        return run
    finally:
        ray.shutdown()


#: the counts that must be whole numbers >= 1, and those >= 0
POSITIVE, NON_NEGATIVE = ("iterations", "batch_size", "minibatch_size", "epochs"), ("env_runners", "seed")


def parse(argv=None) -> Args:
    """The arguments, each checked here (a bad one is the parser's one-line error, exit 2), so
    that nothing reaches Ray's workers that they would fail on."""
    from coop_marl.errors import CoopMarlError
    from coop_marl.task.scenario import load_scenario

    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()).replace("``", ""))
    for f in dataclasses.fields(Args):
        parser.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=f.default)
    args = Args(**vars(parser.parse_args(argv)))
    for name in POSITIVE + NON_NEGATIVE:
        least = 1 if name in POSITIVE else 0
        if getattr(args, name) < least:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)}: expected a whole number >= {least}")
    if args.mode not in ("residual", "scratch"):
        parser.error(f"--mode {args.mode!r}: expected 'residual' or 'scratch'")
    if not 0 < args.scale <= 2:  # (a nan fails this too)
        parser.error(f"--scale {args.scale}: expected the residual's reach α in (0, 2]")
    if not 0 < args.lr < float("inf"):
        parser.error(f"--lr {args.lr}: expected a finite learning rate > 0")
    try:
        load_scenario(args.scenario)
    except CoopMarlError as e:
        parser.error(f"--scenario: {e}")
    return args


if __name__ == "__main__":
    run = train(parse())
    print(f"checkpoint: {run}")
