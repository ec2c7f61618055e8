"""How Bullet's step cost per arm depends on how many arms share one PyBullet world.

    python scripts/physics_worlds.py [--arms 100] [--steps 300]

N iiwa arms 3 m apart on a line (none can touch another), velocity motors at random targets
within the speed limits, two sub-steps per step. Measured in one run, per arm and step:

* bare PyBullet: the N arms in one client, then split over clients of S arms (motors +
  ``stepSimulation`` only), with the largest joint-angle gap to the one-client run;
* ``World.apply`` with ``arms_per_world`` = 0 (one world) and S.

This is the measurement behind ``coop_marl.sim.world.DEFAULT_ARMS_PER_WORLD`` (the scenario key ``arms_per_world``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from coop_marl.sim.robots import get_robot
from coop_marl.sim.world import World


def _bare(bases, groups, commands, robot):
    worlds = []
    for g in groups:
        c = BulletClient(connection_mode=pybullet.DIRECT)
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.loadURDF("plane.urdf")
        ids = [c.loadURDF(str(robot.urdf_path), basePosition=list(bases[i]), useFixedBase=True, flags=c.URDF_USE_INERTIA_FROM_FILE)
               for i in g]
        c.setGravity(0, 0, -9.81)
        c.setTimeStep(0.01)
        worlds.append((c, ids, g))
    joints, forces = list(range(robot.dof)), list(robot.force_limits)
    t0 = time.perf_counter()
    for u in commands:
        for c, ids, g in worlds:
            for body, i in zip(ids, g):
                c.setJointMotorControlArray(body, joints, c.VELOCITY_CONTROL, targetVelocities=u[i].tolist(), forces=forces)
            c.stepSimulation()
            c.stepSimulation()
    seconds = time.perf_counter() - t0
    q = np.zeros((len(bases), robot.dof))
    for c, ids, g in worlds:
        for body, i in zip(ids, g):
            q[i] = [s[0] for s in c.getJointStates(body, joints)]
        c.disconnect()
    return seconds / len(commands) / len(bases), q


def _world(bases, most, commands, robot):
    T = np.tile(np.eye(4), (len(bases), 1, 1))
    T[:, :3, 3] = bases
    w = World(robot, T, physics="dynamic", arms_per_world=most)
    w.reset(np.tile(robot.home, (len(bases), 1)))
    t0 = time.perf_counter()
    for u in commands:
        w.apply(u, 0.0)
    seconds = time.perf_counter() - t0
    w.close()
    return seconds / len(commands) / len(bases)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", type=int, default=100)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 25, 16, 8, 4])
    a = ap.parse_args()
    robot = get_robot("iiwa")
    bases = np.array([[3.0 * i, 0.0, 0.0] for i in range(a.arms)])
    rng = np.random.default_rng(0)
    pool = [rng.uniform(-1, 1, (a.arms, robot.dof)) * robot.velocity_array for _ in range(32)]
    commands = [pool[k % 32] for k in range(a.steps)]
    one, q_one = _bare(bases, [list(range(a.arms))], commands, robot)
    world_one = _world(bases, 0, commands, robot)
    print(f"{a.arms} arms, {a.steps} steps; per arm and step [µs]")
    print("| arms per world | bare PyBullet | / one world | max |Δθ| to one world [rad] | World.apply | / one world |")
    print("|---:|---:|---:|---:|---:|---:|")
    print(f"| {a.arms} (one) | {one * 1e6:.1f} | 1.00 | 0 | {world_one * 1e6:.1f} | 1.00 |")
    for s in a.sizes:
        t, q = _bare(bases, [list(range(k, min(a.arms, k + s))) for k in range(0, a.arms, s)], commands, robot)
        tw = _world(bases, s, commands, robot)
        print(f"| {s} | {t * 1e6:.1f} | {t / one:.2f} | {np.abs(q - q_one).max():.1e} | {tw * 1e6:.1f} | {tw / world_one:.2f} |")


if __name__ == "__main__":
    main()
