"""Dynamic worlds stepped in several PyBullet clients: groups that cannot touch, the same motion."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

import coop_marl
from coop_marl.errors import WorldError
from coop_marl.sim import kinematics as K
from coop_marl.sim import world as world_module
from coop_marl.sim.robots import RobotSpec, get_robot
from coop_marl.sim.world import World, interaction_radius, physics_groups
from coop_marl.specs import DynamicsSpec, ObstacleSpec
from coop_marl.task.scenario import Scenario
from coop_marl.task.trajectory import base_transforms

_MARGIN = world_module.clients._CONTACT_MARGIN


def _line_world(n, spacing, arms_per_world, physics="dynamic"):
    scenario = Scenario.from_dict({"num_arms": n, "topology": {"kind": "line"}, "layout": {"kind": "line", "spacing": spacing},
                                   "physics": physics})
    robot = get_robot(scenario.robot)
    world = World(robot, base_transforms(scenario, robot), scenario.obstacles, scenario.physics, scenario.dt, scenario.dynamics,
                  arms_per_world=arms_per_world)
    world.reset(np.tile(robot.home, (n, 1)))
    return world


@pytest.mark.parametrize("name", ["iiwa", "panda"])
def test_interaction_radius_bounds_every_link_in_random_configurations(name):
    robot = get_robot(name)
    radius = interaction_radius(robot)
    world = _line_world(1, 3.0, 0, physics="kinematic") if name == "iiwa" else None
    if world is None:
        scenario = Scenario.from_dict({"robot": name, "num_arms": 1, "topology": {"kind": "ring"}})
        world = World(robot, base_transforms(scenario, robot), physics="kinematic")
    cid, body, base = world.client_id, world.arm_ids[0], world.bases[0, :3, 3]
    rng = np.random.default_rng(0)
    farthest = 0.0
    for _ in range(200):
        world.set_joint_state(rng.uniform(robot.lower_array, robot.upper_array)[None], np.zeros((1, robot.dof)))
        for link in range(-1, pybullet.getNumJoints(body, physicsClientId=cid)):
            lo, hi = pybullet.getAABB(body, link, physicsClientId=cid)
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            farthest = max(farthest, float(np.linalg.norm(corners - base, axis=1).max()))
    world.close()
    assert farthest <= radius
    assert farthest > 0.85 * radius  # a bound, not a guess many times too large


_SLIDER = """<robot name="slider">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="turn" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <link name="arm"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="slide" type="prismatic"><parent link="arm"/><child link="tip"/><origin xyz="0.2 0 0"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.8" effort="10" velocity="1"/></joint>
  <link name="tip"><collision><geometry><box size="0.05 0.05 0.05"/></geometry></collision>
    <inertial><mass value="0.1"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>
"""


def test_interaction_radius_counts_the_travel_of_prismatic_joints(tmp_path):
    urdf = tmp_path / "slider.urdf"
    urdf.write_text(_SLIDER)
    robot = RobotSpec(name="slider", urdf=str(urdf), joint_names=("turn",), tool_link="arm", tool_offset=(0.0, 0.0, 0.0),
                      lower=(-3.0,), upper=(3.0,), velocity_limits=(1.0,), force_limits=(10.0,), home=(0.0,))
    radius = interaction_radius(robot)
    c = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(urdf), useFixedBase=True, physicsClientId=c)
        pybullet.resetJointState(body, 1, 0.8, physicsClientId=c)  # the slide at its far end
        lo, hi = pybullet.getAABB(body, 1, physicsClientId=c)
    finally:
        pybullet.disconnect(c)
    assert np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))) <= radius < 1.5


def _bases(xs):
    T = np.tile(np.eye(4), (len(xs), 1, 1))
    T[:, 0, 3] = xs
    return T


def test_physics_groups_keep_arms_that_can_touch_in_one_client():
    r = 1.0
    reach = 2 * r + _MARGIN
    xs = [0.0, reach - 1e-6, 10.0, 20.0, 20.0 + reach - 1e-6, 30.0]  # two close pairs, two lone arms
    assert physics_groups(_bases(xs), r, 2) == [[0, 1], [2], [3, 4], [5]]
    assert physics_groups(_bases(xs), r, 3) == [[0, 1, 2], [3, 4, 5]]
    assert physics_groups(_bases(xs), r, 1) == [[0, 1], [2], [3, 4], [5]]  # a pair is never split
    assert physics_groups(_bases(xs), r, 6) == [list(range(6))]  # at most that many: one client
    assert physics_groups(_bases(xs), r, 0) == [list(range(6))]
    # a chain of neighbours each within reach of the next is one group, however long
    assert physics_groups(_bases([0.0, 2.0, 4.0, 6.0, 50.0]), r, 2) == [[0, 1, 2, 3], [4]]
    # just beyond the reach, arms go apart; the order of the arms does not matter
    assert physics_groups(_bases([0.0, reach + 1e-6, 40.0, -1.0]), r, 2) == [[0, 3], [1, 2]]


def _world_at(robot, xs, arms_per_world, **dynamics):
    robot = get_robot(robot)
    world = World(robot, _bases(xs), physics="dynamic", dynamics=DynamicsSpec(**dynamics), arms_per_world=arms_per_world)
    world.reset(np.tile(robot.home, (len(xs), 1)))
    return world


@pytest.mark.parametrize("robot, xs, most, groups, dynamics", [
    ("iiwa", [3.0 * k for k in range(9)], 4, [[0, 1, 2, 3], [4, 5, 6, 7], [8]], {}),
    # arms 0 and 3 can touch: the clients read the arms out of order; model mismatch in each client
    ("iiwa", [0.0, 6.0, 9.0, 1.9, 30.0, 12.0], 2, [[0, 3], [1, 2], [4, 5]], {"payload": 2.0, "joint_friction": 0.5}),
    ("panda", [4.0 * k for k in range(5)], 2, [[0, 1], [2, 3], [4]], {}),  # held finger joints
])
def test_a_world_in_several_clients_moves_like_the_one_client_world(robot, xs, most, groups, dynamics):
    rng = np.random.default_rng(1)
    n = len(xs)
    one, split = _world_at(robot, xs, 0, **dynamics), _world_at(robot, xs, most, **dynamics)
    assert [p.arms for p in split.clients.worlds] == groups and len(one.clients.worlds) == 1
    assert len({p.client._client for p in split.clients.worlds} | {split.bullet._client}) == len(groups) + 1
    # every client that steps arms has the world's gravity, time step and payload (added once)
    d = DynamicsSpec(**dynamics)
    c = pybullet.connect(pybullet.DIRECT)
    body = pybullet.loadURDF(str(one.robot.urdf_path), useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
    mass = pybullet.getDynamicsInfo(body, split.tool_link, physicsClientId=c)[0]  # as loaded
    pybullet.disconnect(c)
    assert split.arm_ids == [] and len(one.arm_ids) == n  # a split world's main client gets its arms when asked
    for w in [*one.clients.worlds, *split.clients.worlds]:
        params = w.client.getPhysicsEngineParameters()
        assert params["gravityAccelerationZ"] == d.gravity and params["fixedTimeStep"] == pytest.approx(0.02 / d.substeps)
        for arm in w.arm_ids:
            assert w.client.getDynamicsInfo(arm, split.tool_link)[0] == pytest.approx(mass + d.payload)
    v = one.robot.velocity_array
    for _ in range(60):
        u = rng.uniform(-0.5, 0.5, (n, one.robot.dof)) * v
        one.apply(u, 0.0)
        split.apply(u, 0.0)
        np.testing.assert_allclose(split.q, one.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(split.dq, one.dq, rtol=0, atol=1e-9)
    assert np.abs(split.q - np.tile(one.robot.home, (n, 1))).max(axis=1).min() > 0.05  # every arm moved
    # the main client mirrors poses and velocities for whoever queries PyBullet
    cid = split.client_id
    for arm in range(n):
        states = pybullet.getJointStates(split.arm_ids[arm], split.joint_indices, physicsClientId=cid)
        np.testing.assert_array_equal([s[0] for s in states], split.q[arm])
        np.testing.assert_array_equal([s[1] for s in states], split.dq[arm])
        frames, _, _ = K.forward(split.robot.chain, split.bases, split.q)
        assert np.abs(split.link_frames(arm)[0] - frames[arm, :, :3, 3]).max() < 1e-5
    clients = [p.client._client for p in split.clients.worlds]
    one.close()
    split.close()
    assert all(not pybullet.getConnectionInfo(c)["isConnected"] for c in clients)


def test_save_and_restore_cover_every_physics_client():
    world = _line_world(6, 3.0, 2)
    assert len(world.clients.worlds) == 3
    u = np.tile(0.6 * world.robot.velocity_array, (6, 1))
    for _ in range(5):
        world.apply(u, 0.0)
    state, q, dq, cmd = world.save(), world.q.copy(), world.dq.copy(), world.command.copy()
    for _ in range(10):
        world.apply(u, 0.0)
    after = world.q.copy()
    world.restore(state, q, dq, cmd)
    np.testing.assert_array_equal(world.read_joint_state()[0], q)  # read back from the physics clients
    for _ in range(10):
        world.apply(u, 0.0)
    np.testing.assert_array_equal(world.q, after)
    world.close()


def test_an_env_split_over_clients_sees_the_moving_obstacles_and_distances_of_one(monkeypatch):
    # two spheres sweeping past arms of the second and third clients (arms 3 and 6)
    sweeps = [{"shape": "sphere", "size": [0.12], "position": [x0, 0.5, 0.7], "motion": "path",
               "points": [[x0, 0.5, 0.7], [x0 + 4.0, 0.5, 0.7]], "speed": 2.5} for x0 in (-3.5, 5.5)]
    fields = {"layout": {"kind": "line", "spacing": 3.0}, "obstacles": sweeps, "physics": "dynamic", "max_cycles": 80}
    one = coop_marl.parallel_env("line8", arms_per_world=0, **fields)
    split = coop_marl.parallel_env("line8", arms_per_world=3, **fields)
    assert len(one.world.clients.worlds) == 1 and [p.arms for p in split.world.clients.worlds] == [[0, 1, 2], [3, 4, 5], [6, 7]]
    rng = np.random.default_rng(2)
    v = one.robot.velocity_array
    o1, _ = one.reset(seed=3)
    o2, _ = split.reset(seed=3)
    near_arms = set()
    for _ in range(80):
        if not one.agents:
            break
        actions = {a: rng.uniform(-0.3, 0.3, 7) * v for a in one.agents}
        o1, r1, _, _, i1 = one.step(actions)
        o2, r2, _, _, i2 = split.step(actions)
        assert o1.keys() == o2.keys()
        # a sphere sweeping through an arm makes contacts, which Bullet's solver visits in
        # another order in another client: the joint angles then differ by about 1e-5 rad
        np.testing.assert_allclose(split.world.q, one.world.q, rtol=0, atol=1e-4)
        for a in o1:
            np.testing.assert_allclose(o2[a], o1[a], rtol=0, atol=1e-2)
            assert r2[a] == pytest.approx(r1[a], abs=1e-3)
            assert i2[a]["min_obstacle_distance"] == pytest.approx(i1[a]["min_obstacle_distance"], abs=1e-4)
        # the obstacles move in every physics client (the arms would hit it there)
        for p in split.world.clients.worlds:
            for k in (0, 1):
                pos, _ = p.client.getBasePositionAndOrientation(p.obstacle_ids[k])
                np.testing.assert_allclose(pos, split.world.obstacle_position[k], atol=1e-12)
        near_arms |= {a for a in i1 if i1[a]["min_obstacle_distance"] < 0.3}
    assert {"arm_3", "arm_6"} <= near_arms  # the spheres passed arms of the second and third clients
    one.close()
    split.close()


@pytest.mark.parametrize("bad", [-1, 2.5, "4", True])
def test_a_bad_arms_per_world_is_named(bad):
    robot = get_robot("iiwa")
    with pytest.raises(WorldError, match=rf"^arms_per_world = {bad!r} must be a whole number >= 0"):
        World(robot, _bases([0.0, 3.0]), physics="dynamic", arms_per_world=bad)
    with pytest.raises(coop_marl.ScenarioError, match=r"arms_per_world"):
        coop_marl.load_scenario("ring4", arms_per_world=bad)


def test_a_split_world_renders_what_the_one_client_world_renders():
    xs = [0.0, 3.0, 6.0]
    one, split = _world_at("iiwa", xs, 0), _world_at("iiwa", xs, 1)
    u = np.tile(0.5 * one.robot.velocity_array, (3, 1))
    for _ in range(10):
        one.apply(u, 0.0)
        split.apply(u, 0.0)
    assert split.arm_ids == []
    view = ((3.0, 0.0, 0.5), 6.0, 30.0, -30.0)
    np.testing.assert_array_equal(split.render(96, 64, *view), one.render(96, 64, *view))
    assert len(split.arm_ids) == 3  # loaded for the picture
    split.apply(-u, 0.0)
    one.apply(-u, 0.0)
    np.testing.assert_array_equal(split.render(96, 64, *view), one.render(96, 64, *view))  # and kept up to date
    q = np.tile(np.array(one.robot.home) + 0.4, (3, 1))
    for w in (one, split):
        w.set_joint_state(q, np.zeros_like(q))
    np.testing.assert_array_equal(split.render(96, 64, *view), one.render(96, 64, *view))
    one.close()
    split.close()


def test_distances_between_arms_of_two_clients_match_the_one_client_world():
    # arm 1 hangs upside down 2.85 m above arm 0: they cannot touch (two clients), but stretched
    # towards each other their tips come within the influence distance: asked of the main client
    robot = get_robot("iiwa")
    bases = _bases([0.0, 0.0, 20.0])
    bases[1, :3, 3] = [0.0, 0.0, 2.85]
    bases[1, :3, :3] = np.diag([1.0, -1.0, -1.0])
    worlds = []
    for most in (0, 1):
        w = World(robot, bases, physics="dynamic", arms_per_world=most)
        w.reset(np.zeros((3, 7)))  # every arm straight along its own z axis
        worlds.append(w)
    one, split = worlds
    assert [p.arms for p in split.clients.worlds] == [[0], [1], [2]]
    st = K.compute_state(robot.chain, bases, one.q, one.dq)
    near_one = one.proximity(st.origins, st.ee, 0.3)
    assert split.arm_ids == []
    near_split = split.proximity(st.origins, st.ee, 0.3)
    assert len(near_one) > 0 and set(near_one.other) == {"arm_0", "arm_1"}
    assert near_split.other == near_one.other and np.array_equal(near_split.arm, near_one.arm)
    np.testing.assert_array_equal(near_split.distance, near_one.distance)
    np.testing.assert_array_equal(near_split.normal, near_one.normal)
    assert len(split.arm_ids) == 3  # the main client received the arms for that question
    one.close()
    split.close()


def test_each_arm_is_asked_about_obstacles_in_its_own_client():
    # arms 0 and 3 can touch, so they share a client: the clients hold the arms out of index order
    robot = get_robot("iiwa")
    xs = [0.0, 6.0, 9.0, 1.9]
    obstacles = [ObstacleSpec(shape="sphere", size=(0.1,), position=(x, 0.35, 0.9)) for x in (1.9, 9.0, 6.0)]
    one, split = (World(robot, _bases(xs), obstacles, physics="dynamic", arms_per_world=most) for most in (0, 2))
    assert [p.arms for p in split.clients.worlds] == [[0, 3], [1, 2]]
    for w in (one, split):
        w.reset(np.tile(robot.home, (4, 1)))
    st = K.compute_state(robot.chain, one.bases, one.q, one.dq)
    a, b = one.proximity(st.origins, st.ee, 0.3), split.proximity(st.origins, st.ee, 0.3)
    assert {f"obstacle_{k}" for k in range(3)} <= set(a.other)
    assert a.other == b.other and np.array_equal(a.arm, b.arm) and np.array_equal(a.distance, b.distance)
    one.close()
    split.close()


def test_the_measurement_script_runs():
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "physics_worlds.py"
    proc = subprocess.run([sys.executable, str(script), "--arms", "6", "--steps", "3", "--sizes", "2"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = [line.split("|")[1].strip() for line in proc.stdout.splitlines() if line.startswith("| ") and "---" not in line]
    assert rows == ["arms per world", "6 (one)", "2"]
