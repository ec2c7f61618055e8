"""The ``coop-marl`` command line."""

from __future__ import annotations

import argparse
import sys


def _demo(args: argparse.Namespace) -> int:
    import numpy as np

    from .kinematics import compute_state
    from .robots import get_robot
    from .scenario import load_scenario
    from .task import Reference, base_transforms, formation_offsets
    from .world import World

    scenario = load_scenario(args.scenario)
    robot = get_robot(scenario.robot)
    bases = base_transforms(scenario, robot)
    offsets, centroid = formation_offsets(scenario, robot, bases)
    reference = Reference(scenario.reference, centroid)
    world = World(robot, bases, scenario.obstacles, scenario.physics, scenario.dt, scenario.dynamics)
    rng = np.random.default_rng(args.seed)
    world.reset(np.tile(robot.home, (scenario.num_arms, 1)))
    for step in range(args.steps):
        u = rng.uniform(-0.1, 0.1, world.q.shape) * robot.velocity_array
        world.apply(u, (step + 1) * scenario.dt)
    state = compute_state(robot.chain, bases, world.q, world.dq)
    r_d, _ = reference(args.steps * scenario.dt)
    error = np.linalg.norm(state.ee - offsets - r_d, axis=1)
    print(f"{scenario.id}: {scenario.num_arms} {robot.name} arms, {args.steps} random steps (seed {args.seed})")
    print(f"tracking error [m]: {np.array2string(error, precision=4)}")
    print(f"manipulability:     {np.array2string(state.manipulability, precision=4)}")
    world.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="coop-marl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="a short seeded rollout of a scenario, printing its metrics")
    demo.add_argument("--scenario", default="ring4")
    demo.add_argument("--steps", type=int, default=200)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=_demo)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
