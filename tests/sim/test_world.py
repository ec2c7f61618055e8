"""The PyBullet world: isolation, stepping, closest points."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl.sim import kinematics as K
from coop_marl.sim.world.distances import near_pairs


def _state(world):
    return K.compute_state(world.robot.chain, world.bases, world.q, world.dq)


def test_two_worlds_in_one_process_do_not_interfere(make_world):
    a, _ = make_world(num_arms=2, layout={"kind": "line", "spacing": 2.0})
    b, _ = make_world(num_arms=2, layout={"kind": "line", "spacing": 2.0})
    assert a.client_id != b.client_id
    u = np.full((2, 7), 0.5)
    for _ in range(10):
        a.apply(u, 0.0)
    pa, _ = a.link_frames(0)
    pb, _ = b.link_frames(0)
    home = np.tile(a.robot.home, (2, 1))
    np.testing.assert_allclose(b.q, home)
    np.testing.assert_allclose(a.q, home + 10 * 0.02 * u)
    assert np.abs(pa - pb).max() > 1e-2  # a moved in PyBullet, b did not
    frames, _, _ = K.forward(b.robot.chain, b.bases, b.q)
    assert np.abs(pb - frames[0, :, :3, 3]).max() < 1e-5


def test_kinematic_step_integrates_exactly(make_world):
    world, s = make_world(num_arms=3)
    q0 = world.q.copy()
    u = np.random.default_rng(0).uniform(-1, 1, q0.shape)
    world.apply(u, s.dt)
    np.testing.assert_array_equal(world.q, q0 + u * s.dt)
    np.testing.assert_array_equal(world.dq, u)
    # PyBullet's bodies moved with it (single precision).
    for arm in range(3):
        pos, _ = world.link_frames(arm)
        frames, _, _ = K.forward(world.robot.chain, world.bases, world.q)
        assert np.abs(pos - frames[arm, :, :3, 3]).max() < 1e-5


def test_dynamic_step_tracks_a_velocity_command_under_gravity(make_world):
    world, s = make_world(num_arms=1, physics="dynamic", dynamics={"substeps": 8})
    u = np.zeros((1, 7))
    u[0, 0] = 0.5  # turn about the vertical axis
    for _ in range(25):
        world.apply(u, 0.0)
    q, dq = world.read_joint_state()
    assert dq[0, 0] == pytest.approx(0.5, abs=0.05)
    assert q[0, 0] - world.robot.home[0] == pytest.approx(0.5 * 25 * s.dt, rel=0.1)
    # the other joints hold against gravity
    assert np.abs(q[0, 1:] - np.array(world.robot.home[1:])).max() < 0.05


def test_dynamic_actuator_lag_slows_the_response(make_world):
    fast, _ = make_world(num_arms=1, physics="dynamic")
    slow, _ = make_world(num_arms=1, physics="dynamic", dynamics={"actuator_lag": 0.2})
    u = np.zeros((1, 7))
    u[0, 0] = 1.0
    for w in (fast, slow):
        for _ in range(3):
            w.apply(u, 0.0)
    assert slow.read_joint_state()[1][0, 0] < 0.5 * fast.read_joint_state()[1][0, 0]


def test_closest_point_to_a_sphere_obstacle(make_world):
    from coop_marl.sim.robots import get_robot

    centre = get_robot("iiwa").home_tool_position + np.array([0.25, 0.0, 0.0])
    world, s = make_world(
        num_arms=1,
        layout={"kind": "explicit", "poses": [[0, 0, 0, 0]]},
        obstacles=[{"shape": "sphere", "size": [0.05], "position": centre.tolist()}],
    )
    st = _state(world)
    prox = world.proximity(st.origins, st.ee, 0.3)
    assert len(prox) > 0 and set(prox.other) == {"obstacle_0"}
    k = int(np.argmin(prox.distance))
    np.testing.assert_allclose(np.linalg.norm(prox.normal, axis=1), 1.0, atol=1e-5)
    # the arm point lies at `distance` from the sphere surface, along the normal
    surface = prox.point[k] - prox.distance[k] * prox.normal[k]
    assert np.linalg.norm(surface - centre) == pytest.approx(0.05, abs=1e-3)
    assert 0.0 < prox.distance[k] < 0.2
    assert prox.joints[k] >= 1
    assert world.proximity(st.origins, st.ee, 0.01).min_distance(1)[0] == np.inf


def test_closest_points_between_arms_are_symmetric(make_world):
    world, s = make_world(num_arms=2, layout={"kind": "line", "spacing": 0.45})
    st = _state(world)
    prox = world.proximity(st.origins, st.ee, 0.3)
    assert set(prox.other) == {"arm_0", "arm_1"}
    d = prox.min_distance(2)
    assert d[0] == pytest.approx(d[1])
    far, _ = make_world(num_arms=2, layout={"kind": "line", "spacing": 4.0})
    st = _state(far)
    assert len(far.proximity(st.origins, st.ee, 0.3)) == 0


def test_moving_obstacle_follows_its_path(make_world):
    world, _ = make_world(
        num_arms=1,
        obstacles=[{"shape": "box", "size": [0.05, 0.05, 0.05], "position": [1.0, 1.0, 0.5], "motion": "circle", "radius": 0.2, "period": 4.0}],
    )
    world.move_obstacles(1.0)  # a quarter turn
    np.testing.assert_allclose(world.obstacle_position[0], [1.0, 1.2, 0.5], atol=1e-12)
    np.testing.assert_allclose(world.obstacle_velocity[0], [-0.2 * 2 * np.pi / 4.0, 0.0, 0.0], atol=1e-12)
    pos = world.bullet.getBasePositionAndOrientation(world.obstacle_ids[0])[0]
    np.testing.assert_allclose(pos, [1.0, 1.2, 0.5], atol=1e-6)


def test_close_is_idempotent_and_guards_use(make_world):
    from coop_marl.errors import WorldError

    world, _ = make_world(num_arms=1)
    world.close()
    world.close()
    with pytest.raises(WorldError, match="closed"):
        world.apply(np.zeros((1, 7)), 0.0)


def test_render_returns_an_rgb_frame(make_world):
    world, _ = make_world(num_arms=2)
    img = world.render(64, 48, (0, 0, 0.4), 2.5, 30, -30)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 0


def test_compiled_pruning_equals_the_numpy_one(make_world, monkeypatch):
    from coop_marl.sim import kernels as _kernels
    from coop_marl.sim.world.distances import near_pairs

    if not _kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    world, _ = make_world(
        num_arms=6, layout={"kind": "circle", "radius": 0.9},
        obstacles=[{"shape": "sphere", "size": [0.1], "position": [0.0, 0.0, 0.6]}, {"shape": "box", "size": [0.1, 0.2, 0.1], "position": [0.5, 0.5, 1.0]}],
    )
    rng = np.random.default_rng(0)
    for _ in range(20):
        world.reset(np.tile(world.robot.home, (6, 1)) + rng.uniform(-0.8, 0.8, (6, 7)))
        st = _state(world)
        for margin in (0.05, 0.3, 1.0):
            fast = near_pairs(world, st.origins, st.ee, margin)
            with monkeypatch.context() as m:
                m.setattr(_kernels, "AVAILABLE", False)
                slow = near_pairs(world, st.origins, st.ee, margin)
            assert sorted(map(tuple, fast[0])) == sorted(map(tuple, slow[0]))
            assert sorted(map(tuple, fast[1])) == sorted(map(tuple, slow[1]))


def test_the_sweep_finds_the_all_pairs_loop_s_pairs_in_its_order_and_grows_its_room(make_world):
    """Many arms sweep along x (no N² loop or buffer): the same pairs, in the same order, as the
    all-pairs kernel, even when a step has more near pairs than the buffer had room for."""
    from coop_marl.sim import kernels as _kernels
    from coop_marl.sim.world.distances import SWEEP_FROM

    if not _kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    n = SWEEP_FROM + 6
    world, _ = make_world(num_arms=n, layout={"kind": "grid", "spacing": 0.45},
                          obstacles=[{"shape": "sphere", "size": [0.2], "position": [0.6, 0.6, 0.6]}])
    world.broad_phase.arm_pair_buf = np.empty((3, 2), dtype=np.int64)  # too little room: the sweep must grow it
    rng = np.random.default_rng(1)
    for _ in range(5):
        world.reset(np.tile(world.robot.home, (n, 1)) + rng.uniform(-0.6, 0.6, (n, 7)))
        st = _state(world)
        for margin in (0.05, 0.3):
            swept = near_pairs(world, st.origins, st.ee, margin)
            every, obs = np.empty((n * (n - 1) // 2, 2), dtype=np.int64), np.empty((n, 2), dtype=np.int64)
            na, no = _kernels.prune_kernel(world.broad_phase.base_pos, np.ascontiguousarray(st.origins), np.ascontiguousarray(st.ee),
                                           world.robot.link_radius, world.obstacle_position, world.broad_phase.obstacle_extent, margin,
                                           every, obs)
            assert swept[0] == every[:na].tolist() and swept[1] == obs[:no].tolist()
    assert len(world.broad_phase.arm_pair_buf) > 3 and na > 3  # it grew, and the case had more pairs than the first room


@pytest.mark.slow
def test_segment_distances_are_the_closest_points_of_the_two_segments():
    from coop_marl.sim import kernels as _kernels
    from coop_marl.sim.world.distances import segment_gaps

    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 801)
    for trial in range(400):
        p = rng.normal(size=(4, 3))
        kind = trial % 5
        if kind == 1:  # a segment that is a point
            p[1] = p[0]
        elif kind == 2:  # parallel segments
            p[3] = p[2] + (p[1] - p[0]) * rng.uniform(-2, 2)
        elif kind == 3:  # two points
            p[1], p[3] = p[0], p[2]
        elif kind == 4:  # collinear and overlapping
            p[2], p[3] = p[0] + 0.3 * (p[1] - p[0]), p[0] + 1.7 * (p[1] - p[0])
        a, b = p[0] + s[:, None] * (p[1] - p[0]), p[2] + s[:, None] * (p[3] - p[2])
        sampled = np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1)).min()  # ≥ the true distance, within the sampling step
        step = (np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[3] - p[2])) / 800
        got = float(segment_gaps(p[0], p[1], p[2], p[3]))
        assert sampled - step - 1e-12 <= got <= sampled + 1e-12
        if _kernels.AVAILABLE:
            assert np.sqrt(_kernels._segment_gap2(p[0], p[1], p[2], p[3])) == pytest.approx(got, abs=1e-12)


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_the_broad_phase_skips_only_arm_pairs_pybullet_finds_beyond_the_influence(make_world, robot):
    from coop_marl.sim.world.distances import near_pairs, polyline_gap

    world, _ = make_world(num_arms=3, robot=robot, layout={"kind": "circle", "radius": 0.45})
    rng = np.random.default_rng(5)
    lo, hi, r = np.array(world.robot.lower), np.array(world.robot.upper), world.robot.link_radius
    skipped = kept = 0
    for _ in range(60):
        world.reset(rng.uniform(lo, hi, (3, world.robot.dof)))
        world.sync()
        st = _state(world)
        for margin in (0.05, 0.3):
            near = {tuple(pair) for pair in near_pairs(world, st.origins, st.ee, margin)[0]}
            for i, j in ((0, 1), (0, 2), (1, 2)):
                found = world.bullet.getClosestPoints(world.arm_ids[i], world.arm_ids[j], margin)
                if (i, j) in near:
                    kept += 1
                else:
                    skipped += 1
                    assert not found, f"arms {i}, {j} skipped but {min(x[8] for x in found):.3f} m apart"
            # the bound behind it: the geometry lies within link_radius of the polyline
            pts = [np.vstack([world.bases[i, :3, 3], st.origins[i], st.ee[i]]) for i in range(3)]
            exact = world.bullet.getClosestPoints(world.arm_ids[0], world.arm_ids[1], 10.0)
            assert min(x[8] for x in exact) >= polyline_gap(pts[0], pts[1]) - 2 * r
    assert skipped > 10 and kept > 10  # both branches were taken


def _episode(env, lazy: bool, steps: int, seed: int):
    """Observations, rewards and infos of one seeded random-command episode, and how many arm
    poses were written to PyBullet."""
    env.world.lazy_sync = lazy
    writes = []
    inner = env.world._reset_joints
    env.world._reset_joints = lambda *a: (writes.append(a[0]), inner(*a))[1]
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    vmax = env.robot.velocity_array
    out = [(obs, {}, infos)]
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, _, _, infos = env.step({a: rng.uniform(-0.6, 0.6, env.robot.dof) * vmax for a in env.agents})
        out.append((obs, rew, infos))
    return out, len(writes)


@pytest.mark.parametrize("name, fields, skips", [
    ("obstacles6", {}, True),  # moving obstacles crossing the arms' space
    ("ring4", {"layout": {"kind": "circle", "radius": 0.8}}, False),  # arms close together: always near
    ("line8", {"obstacles": [{"shape": "box", "size": [0.1, 0.1, 0.1], "position": [0.0, 0.4, 0.6], "motion": "path",
                              "points": [[-1.5, 0.4, 0.6], [1.5, 0.4, 0.6]], "speed": 0.8}]}, True),
])
def test_lazy_pybullet_sync_gives_the_always_synced_episode_bit_for_bit(name, fields, skips):
    lazy, n_lazy = _episode(coop_marl.parallel_env(name, max_cycles=120, **fields), True, 120, seed=4)
    always, n_always = _episode(coop_marl.parallel_env(name, max_cycles=120, **fields), False, 120, seed=4)
    assert len(lazy) == len(always)
    near = 0
    for (o1, r1, i1), (o2, r2, i2) in zip(lazy, always):
        assert o1.keys() == o2.keys() and r1 == r2 and i1 == i2
        for a in o1:
            assert np.array_equal(o1[a], o2[a]), a
        near += sum(i["min_obstacle_distance"] < 0.3 for i in i1.values())
    assert near > 0  # the episode did bring links within the influence distance of something
    # the lazy world skipped poses nobody asked for (none where every arm is always near another)
    assert n_lazy < n_always if skips else n_lazy == n_always


@pytest.mark.parametrize("robot, shared", [("iiwa", False), ("panda", False), ("iiwa", True)])
def test_a_world_moved_to_another_layout_is_the_world_built_there(make_world, monkeypatch, robot, shared):
    """relayout (another draw of the same arms): every arm moved to the new bases, the obstacles
    made anew; its link frames and closest points are those of a world built there (to 1e-6 m: a
    loaded body sits where single precision puts it), over shared shapes too (an arm made before
    the move and one made after it)."""
    from coop_marl.sim.world import core

    if shared:
        monkeypatch.setattr(core, "SHARED_FROM", 3)
    before = {"kind": "explicit", "poses": [[0, 0, 0, 0], [2.0, 0.5, 0.0, 1.0], [-1.5, 1.0, 0.1, -2.0]]}
    after = {"kind": "explicit", "poses": [[0.3, -0.2, 0.0, 0.7], [0.9, 0.4, 0.05, 2.5], [-0.4, 0.6, 0.0, -1.2]]}
    box = {"shape": "box", "size": [0.1, 0.1, 0.1], "position": [0.9, -0.6, 0.3]}
    ball = {"shape": "sphere", "size": [0.07], "position": [0.35, 0.1, 0.5]}
    moved, _ = make_world(num_arms=3, robot=robot, layout=before, obstacles=[box])
    if shared:
        moved.sync([0])  # arm 0 has a body before the move, the others not yet
        assert moved.made_arms == 1
    built, scenario = make_world(num_arms=3, robot=robot, layout=after, obstacles=[ball, box])
    client = moved.client_id if not shared else None
    moved.relayout(built.bases, scenario.obstacles, scenario.dt)
    assert len(moved.obstacle_ids) == 2 and moved.obstacle_specs == built.obstacle_specs
    if client is not None:
        assert moved._client._client == client  # the same PyBullet client: nothing loaded again
    rng = np.random.default_rng(2)
    found = 0
    for _ in range(8):
        q = rng.uniform(built.robot.lower_array, built.robot.upper_array, (3, built.robot.dof))
        for w in (moved, built):
            w.reset(q)
        for arm in range(3):
            np.testing.assert_allclose(moved.link_frames(arm)[0], built.link_frames(arm)[0], atol=1e-6)  # (single precision)
        st = _state(built)
        a, b = moved.proximity(st.origins, st.ee, 0.6), built.proximity(st.origins, st.ee, 0.6)
        assert list(zip(a.arm, a.link, a.other)) == list(zip(b.arm, b.link, b.other))
        # loadURDF places a body in single precision (its base 2e-8 m off the pose asked, measured); relayout places
        # it from the pose in double: the two worlds' distances agree to what that moves
        np.testing.assert_allclose(a.distance, b.distance, atol=1e-6)
        found += len(a)
    assert found > 10  # near pairs were compared, obstacles among them
    with pytest.raises(coop_marl.errors.WorldError, match="relayout\\(\\) moves the 3 arms of an open, headless kinematic"):
        moved.relayout(np.tile(np.eye(4), (4, 1, 1)), (), 0.02)  # another arm count
