"""Env throughput: steps/s and arm-steps/s under random actions, one process, one core.

    python scripts/bench_env.py [--scenario ring4] [--steps 5000]

Reports the median of 5 batches for kinematic and dynamic physics. For scale (measured on
this machine by earlier sessions): panda-gym's single-arm PandaReach runs about 1,200 steps/s,
MaMuJoCo's 7-DOF Pusher about 14,600 arm-steps/s.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import coop_marl


def throughput(scenario: str, physics: str, steps: int, batches: int = 5) -> tuple[float, int]:
    env = coop_marl.parallel_env(scenario, physics=physics, max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = [
        {a: rng.uniform(-1, 1, env.robot.dof) * env.robot.velocity_array for a in env.possible_agents}
        for _ in range(64)
    ]
    rates = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for k in range(steps):
            env.step(pool[k % 64])
        rates.append(steps / (time.perf_counter() - t0))
    n = env.scenario.num_arms
    env.close()
    return float(np.median(rates)), n


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="ring4")
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args(argv)
    print(f"{'scenario':<10} {'physics':<10} {'env steps/s':>12} {'arm-steps/s':>12}")
    for physics in ("kinematic", "dynamic"):
        rate, n = throughput(args.scenario, physics, args.steps)
        print(f"{args.scenario:<10} {physics:<10} {rate:>12,.0f} {rate * n:>12,.0f}")


if __name__ == "__main__":
    main()
