"""Arms over shared collision shapes: the URDF's kinematic tree and geometry, a fraction of its memory."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

import coop_marl
from coop_marl import policies
from coop_marl.sim import kinematics as K
from coop_marl.sim.robots import get_robot
from coop_marl.sim.world import core
from coop_marl.sim.world.shared import SharedArms

POSE = ([0.6, 0.1, 0.0], [0.0, 0.0, 0.38268343, 0.92387953])


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_shared_arms_have_the_urdf_s_joints_link_frames_and_closest_points(robot):
    spec = get_robot(robot)
    c = BulletClient(connection_mode=pybullet.DIRECT)
    flags = c.URDF_USE_INERTIA_FROM_FILE
    urdf = [c.loadURDF(str(spec.urdf_path), [0, 0, 0], useFixedBase=True, flags=flags),
            c.loadURDF(str(spec.urdf_path), POSE[0], POSE[1], useFixedBase=True, flags=flags)]
    shared = SharedArms(c, spec.urdf_path)
    mine = [shared.load([0, 0, 0], [0, 0, 0, 1]), shared.load(*POSE)]
    names = [c.getJointInfo(urdf[0], j)[1].decode() for j in range(c.getNumJoints(urdf[0]))]
    assert shared.joint_names == names and c.getNumJoints(mine[0]) == len(names)
    assert shared.parent_indices == [c.getJointInfo(urdf[0], j)[16] for j in range(len(names))]
    moving = [names.index(n) for n in spec.joint_names]
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(12):
        qs = rng.uniform(-1.5, 1.5, (2, len(moving)))
        for pair in (urdf, mine):
            for body, q in zip(pair, qs):
                for j, v in zip(moving, q):
                    c.resetJointState(body, j, v)
        for j in range(len(names)):
            a = c.getLinkState(urdf[1], j, computeForwardKinematics=1)
            b = c.getLinkState(mine[1], j, computeForwardKinematics=1)
            np.testing.assert_allclose(a[4], b[4], atol=1e-9)
            np.testing.assert_allclose(a[5], b[5], atol=1e-9)
        x = sorted((p[3], p[4], p[8]) for p in c.getClosestPoints(*urdf, 0.5))
        y = sorted((p[3], p[4], p[8]) for p in c.getClosestPoints(*mine, 0.5))
        assert [p[:2] for p in x] == [p[:2] for p in y]
        np.testing.assert_allclose([p[2] for p in x], [p[2] for p in y], atol=1e-9)
        found += len(x)
    assert found > 0  # the arms came within 0.5 m: the distances were compared
    c.disconnect()


def test_a_world_of_many_arms_shares_its_shapes_and_steps_the_same_episode(monkeypatch):
    """A world from SHARED_FROM arms on builds its arms over shared shapes; an episode of it is the
    URDF-loaded world's (the closest points among them)."""
    def roll():
        env = coop_marl.parallel_env("obstacles6", max_cycles=20)
        policy = policies.make("qp_observer", env)
        obs, _ = env.reset(seed=2)
        policy.reset(2)
        out = []
        for _ in range(20):
            obs, rew, *_ = env.step(policy(obs))
            out.append((np.stack(list(obs.values())), np.array(list(rew.values()))))
        shared = env.world._shared is not None
        env.close()
        return out, shared

    alone, shared = roll()
    assert not shared
    monkeypatch.setattr(core, "SHARED_FROM", 6)
    together, shared = roll()
    assert shared
    for (o1, r1), (o2, r2) in zip(alone, together):
        np.testing.assert_allclose(o1, o2, atol=1e-9)
        np.testing.assert_allclose(r1, r2, atol=1e-9)


def test_an_arm_over_shared_shapes_gets_its_body_when_a_question_first_needs_it(monkeypatch):
    """Arms 3 m apart with one box beside one of them: only the arms a closest-point query involves are
    made while stepping; a picture makes none; save (and arm_ids) make every arm, each where its
    joint angles say (PyBullet's link frames against the env's forward kinematics)."""
    monkeypatch.setattr(core, "SHARED_FROM", 5)
    box = {"shape": "box", "size": [0.1, 0.1, 0.1], "position": [0.45, 0.0, 0.5]}
    env = coop_marl.parallel_env("ring4", num_arms=5, topology="line", layout={"kind": "line", "spacing": 3.0},
                                 obstacles=[box], max_cycles=50, informed=[0], render_mode="rgb_array")
    world = env.world
    assert world._shared is not None and world.made_arms == 0
    obs, _ = env.reset(seed=1)
    policy = policies.make("qp_observer", env)
    policy.reset(1)
    for _ in range(5):
        obs = env.step(policy(obs))[0]
    near = int(np.argmin(np.linalg.norm(world.bases[:, :3, 3] - box["position"], axis=1)))
    made = [i for i, body in enumerate(world._arm_ids) if body >= 0]
    assert made == [near]  # the arm beside the box, asked about it; the others 3 m away never were
    env.render()
    assert world.made_arms == 1
    world.save()
    assert world.made_arms == 5 and len(set(world._arm_ids)) == 5 and len(world.bodies) == 1 + 5 + 1
    frames = K.forward(world.robot.chain, world.bases, world.q)[0]
    for arm in (near, (near + 1) % 5):  # one made while stepping, one by save
        pos, _ = world.link_frames(arm)
        assert np.abs(pos - frames[arm, :, :3, 3]).max() < 1e-5
    env.close()
