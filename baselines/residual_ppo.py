"""Residual PPO on the patent's QP: parameter-shared SB3 PPO over all arms of several scenario
copies (``coop_marl.vector_env``), learning a correction a ∈ [−1, 1]^m with u = Π(u_qp + α·a⊙θ̇_max).

    python baselines/residual_ppo.py --scenario mismatch4 --total-steps 200000 --out runs

Writes ``<out>/<run name>/policy.json`` and ``policy.safetensors`` (the data-only checkpoint
that evaluation reads), ``model.zip`` and ``config.json`` (SB3's, for resuming) and
``progress.csv``; evaluate with ``coop_marl.policies.make("residual_ppo", env, path="<out>/<run
name>")`` or ``coop-marl leaderboard --policies qp residual_ppo=<out>/<run name>``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Args:
    """Training arguments (every field is a ``--flag``)."""

    scenario: str = "ring4"  # bundled name or TOML path
    total_steps: int = 200_000  # agent-steps (each vector step counts every arm of every env)
    seed: int = 0
    num_envs: int = 2  # copies of the scenario (× arms = SB3 envs)
    num_cpus: int = 0  # worker processes for the copies (0: all in this process)
    torch_threads: int = 1  # small MLPs: more threads only contend with the simulation
    out: str = "runs"  # output folder
    device: str = "cpu"
    scale: float = 0.2  # α: the residual's reach as a fraction of the velocity limits
    learning_rate: float = 3e-4
    n_steps: int = 256  # steps per SB3 env per rollout
    batch_size: int = 512
    n_epochs: int = 5
    gamma: float = 0.98
    log_std_init: float = -1.0
    mode: str = "residual"  # "residual" (on the QP) or "scratch" (PPO from scratch, projected)
    base: str = "qp"  # the residual's QP: "qp" (the patent's) or "qp_observer" (with the reference observer)
    progress: bool = True

    @property
    def run_name(self) -> str:
        if self.mode != "residual":
            return f"ppo_{Path(self.scenario).stem}_s{self.seed}"
        on = "" if self.base == "qp" else f"_{self.base}"
        return f"residual_ppo{on}_{Path(self.scenario).stem}_s{self.seed}"


def train(args: Args) -> Path:
    """Train, save the checkpoint with its config, return the run folder."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    torch.set_num_threads(args.torch_threads)
    import coop_marl
    from coop_marl.training import rollout_clock, save_checkpoint, zero_last_layer

    run = Path(args.out) / args.run_name
    base = args.base if args.mode == "residual" else None
    vec = coop_marl.vector_env(args.scenario, args.num_envs, args.mode, scale=args.scale, base=base,
                               workers=args.num_cpus, seed=args.seed)
    model = PPO(
        "MlpPolicy", vec, learning_rate=args.learning_rate, n_steps=args.n_steps, batch_size=args.batch_size,
        n_epochs=args.n_epochs, gamma=args.gamma, seed=args.seed, device=args.device, verbose=0,
        policy_kwargs={"log_std_init": args.log_std_init, "net_arch": [128, 128]},
    )
    if args.mode == "residual":
        zero_last_layer(model)  # the run starts as the QP
    run.mkdir(parents=True, exist_ok=True)
    model.set_logger(configure(str(run), ["csv"]))
    clock = rollout_clock()
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.total_steps, progress_bar=args.progress, callback=clock)
    elapsed = time.perf_counter() - t0
    spaces = {"observation": list(vec.observation_space.shape), "action": list(vec.action_space.shape)}
    config = {
        "package_version": coop_marl.__version__, "scenario_digest": coop_marl.load_scenario(args.scenario).digest(),
        "seed": args.seed,
        "algorithm": "ppo", "mode": args.mode, "base": base or "zero", "scale": args.scale, "scenario": args.scenario,
        "spaces": spaces, "args": dataclasses.asdict(args), "agent_steps": int(model.num_timesteps),
        "train_seconds": elapsed, "agent_steps_per_second": model.num_timesteps / elapsed,
        "collection_seconds": clock.collecting, "learning_seconds": elapsed - clock.collecting,
        "collection_agent_steps_per_second": model.num_timesteps / max(clock.collecting, 1e-9),
    }
    save_checkpoint(model, run, config)
    vec.close()
    return run


def parse(argv=None, defaults: Args | None = None) -> Args:
    defaults = defaults or Args()
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()).replace("``", ""))
    for f in dataclasses.fields(Args):
        value = getattr(defaults, f.name)
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=value)
        else:
            parser.add_argument(flag, type=type(value), default=value)
    return Args(**vars(parser.parse_args(argv)))


if __name__ == "__main__":
    a = parse()
    run = train(a)
    print(json.dumps({k: v for k, v in json.loads((run / "config.json").read_text()).items() if k != "args"}, indent=1))
    print(f"checkpoint: {run}")
