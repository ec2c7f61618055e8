"""Raw-speed budget of the world and kinematics layer, against the bare PyBullet calls.

    python scripts/bench_world.py [--repeats 2000]

Measures, in one run so that ratios hold on a noisy machine:

* the floor: per arm, ``getJointStates`` + ``getLinkStates(computeForwardKinematics=1)`` —
  what a PyBullet-based reader needs for joint state and forward kinematics — and
  ``resetJointStatesMultiDof`` for a kinematic step;
* ours: reading the state of all arms (joint state, FK, J, ∂μ/∂θ) in kinematic mode (the
  joint state is the world's own) and in dynamic mode (``getJointStates`` per arm), and a
  kinematic ``World.apply``;
* the same at N = 4 and N = 100 (arms 3 m apart on a line), per arm.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from coop_marl.sim.kinematics import compute_state
from coop_marl.sim.robots import get_robot
from coop_marl.sim.world import World
from coop_marl.task.scenario import Scenario
from coop_marl.task.trajectory import base_transforms


def _per_call(fn, repeats: int) -> float:
    """Median over 5 batches of the time of one call [µs]."""
    batches = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        batches.append((time.perf_counter() - t0) / repeats * 1e6)
    return float(np.median(batches))


def measure(num_arms: int, repeats: int) -> dict[str, float]:
    layout = {"kind": "circle", "radius": 1.2} if num_arms <= 8 else {"kind": "line", "spacing": 3.0}
    scenario = Scenario.from_dict({"num_arms": num_arms, "layout": layout})
    robot = get_robot(scenario.robot)
    bases = base_transforms(scenario, robot)
    world = World(robot, bases)
    world.reset(np.tile(robot.home, (num_arms, 1)))
    c, joints, arms = world._client, world.joint_indices, world.arm_ids
    get_joints, get_links, reset = c.getJointStates, c.getLinkStates, c.resetJointStatesMultiDof
    targets = [[[v] for v in row] for row in world.q.tolist()]
    u = np.zeros_like(world.q)

    def floor_read():
        for arm in arms:
            get_joints(arm, joints)
            get_links(arm, joints, computeForwardKinematics=1)

    def floor_step():
        for arm, t in zip(arms, targets):
            reset(arm, joints, t)

    out = {
        "floor_read": _per_call(floor_read, repeats),
        "read_kinematic": _per_call(lambda: compute_state(robot.chain, bases, world.q, world.dq), repeats),
        "read_dynamic": _per_call(
            lambda: compute_state(robot.chain, bases, *world.read_joint_state()), repeats
        ),
        "floor_step": _per_call(floor_step, repeats),
        "step_kinematic": _per_call(lambda: world.apply(u, 0.0), repeats),
    }
    world.close()
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args(argv)
    results = {n: measure(n, args.repeats if n < 50 else max(args.repeats // 20, 20)) for n in (4, 100)}
    print(f"{'N':>4} {'what':<16} {'ours [µs]':>10} {'floor [µs]':>11} {'ratio':>6} {'per arm [µs]':>13}")
    for n, r in results.items():
        for name, floor in (("read_kinematic", "floor_read"), ("read_dynamic", "floor_read"), ("step_kinematic", "floor_step")):
            print(f"{n:>4} {name:<16} {r[name]:>10.1f} {r[floor]:>11.1f} {r[name] / r[floor]:>6.2f} {r[name] / n:>13.2f}")
    for name in ("read_kinematic", "read_dynamic", "step_kinematic"):
        ratio = (results[100][name] / 100) / (results[4][name] / 4)
        print(f"per-arm cost N=100 / N=4, {name}: {ratio:.2f}")


if __name__ == "__main__":
    main()
