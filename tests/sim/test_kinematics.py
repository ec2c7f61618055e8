"""Kinematics against finite differences of the world-frame forward kinematics (float64)."""

from __future__ import annotations

import numpy as np
import pytest

from coop_marl.sim import kinematics as K
from coop_marl.sim.robots import ROBOTS, get_robot

H_STEP = 1e-6
CONFIGS = 50


def _random_bases(rng, n):
    return np.stack(
        [K.pose_matrix(rng.uniform(-2, 2, 3), rng.uniform(-np.pi, np.pi, 3)) for _ in range(n)]
    )


def _samples(name):
    robot = get_robot(name)
    rng = np.random.default_rng(1234)
    q = rng.uniform(robot.lower_array, robot.upper_array, size=(CONFIGS, robot.dof))
    return robot, _random_bases(rng, CONFIGS), q


def _central(f, q, h=H_STEP):
    """Central differences of f(q) (N, ...) along every joint: (N, m, ...)."""
    cols = []
    for k in range(q.shape[1]):
        e = np.zeros_like(q)
        e[:, k] = h
        cols.append((f(q + e) - f(q - e)) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_jacobian_matches_finite_differences(name):
    robot, bases, q = _samples(name)
    state = K.compute_state(robot.chain, bases, q, np.zeros_like(q))
    fd = _central(lambda x: K.forward(robot.chain, bases, x)[2], q)  # (N, m, 3)
    err = np.abs(fd.swapaxes(1, 2) - state.jacobian).max()
    assert err < 1e-6, err


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_hessian_matches_finite_differences(name):
    robot, bases, q = _samples(name)

    def jac(x):
        frames, axes, tool = K.forward(robot.chain, bases, x)
        return K.jacobian(axes, frames[:, :, :3, 3], tool)

    frames, axes, tool = K.forward(robot.chain, bases, q)
    H = K.hessian(axes, K.jacobian(axes, frames[:, :, :3, 3], tool))
    fd = _central(jac, q)  # (N, m, 3, m): d J / d q_j
    scale = np.abs(fd).max(axis=(1, 2, 3), keepdims=True)
    assert (np.abs(fd - H) / scale).max() < 1e-5


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_manipulability_gradient_matches_finite_differences(name):
    robot, bases, q = _samples(name)
    state = K.compute_state(robot.chain, bases, q, np.zeros_like(q))
    fd = _central(lambda x: K.compute_state(robot.chain, bases, x, x).manipulability, q)
    scale = np.abs(fd).max(axis=1, keepdims=True)
    assert (np.abs(fd - state.manipulability_gradient) / scale).max() < 1e-5
    # The O(m) contraction equals the direct trace formula over the full Hessian.
    mu, M_inv = K.manipulability(state.jacobian)
    direct = K.manipulability_gradient_from_hessian(
        state.jacobian, K.hessian(state.axes, state.jacobian), mu, M_inv
    )
    np.testing.assert_allclose(direct, state.manipulability_gradient, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_manipulability_is_yoshikawa(name):
    robot, bases, q = _samples(name)
    state = K.compute_state(robot.chain, bases, q, np.zeros_like(q))
    J = state.jacobian
    expected = np.sqrt(np.linalg.det(J @ J.swapaxes(1, 2)))
    np.testing.assert_allclose(state.manipulability, expected, rtol=1e-9, atol=1e-12)
    # μ does not depend on where the base stands.
    moved = K.compute_state(robot.chain, np.tile(np.eye(4), (CONFIGS, 1, 1)), q, q)
    np.testing.assert_allclose(moved.manipulability, state.manipulability, rtol=1e-9)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_point_jacobian_of_a_point_on_an_inner_link(name):
    robot, bases, q = _samples(name)
    rng = np.random.default_rng(7)
    for n in range(0, CONFIGS, 5):
        link = int(rng.integers(1, robot.dof))  # joint frame index; moved by joints 0..link
        local = np.append(rng.uniform(-0.1, 0.1, 3), 1.0)

        def point(x):
            frames, _, _ = K.forward(robot.chain, bases[n : n + 1], x)
            return (frames[:, link] @ local)[:, :3]

        frames, axes, _ = K.forward(robot.chain, bases[n : n + 1], q[n : n + 1])
        p = (frames[0, link] @ local)[:3]
        J = K.point_jacobian(axes[0], frames[0, :, :3, 3], p, link + 1)
        fd = _central(point, q[n : n + 1])[0].T
        assert np.abs(J - fd).max() < 1e-6
        assert np.all(J[:, link + 1 :] == 0)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_forward_kinematics_matches_pybullet_link_frames(name, make_world):
    """Our float64 chain agrees with PyBullet's (single-precision) link frames, rotated bases too."""
    world, scenario = make_world(
        robot=name,
        num_arms=3,
        layout={"kind": "explicit", "poses": [[0, 0, 0, 0], [2.5, 1.0, 0.3, 2.0], [-2.0, 2.0, 0.0, -2.8]]},
    )
    robot = world.robot
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(robot.lower_array, robot.upper_array, size=(3, robot.dof))
        world.reset(q)
        frames, _, _ = K.forward(robot.chain, world.bases, q)
        for arm in range(3):
            pos, _ = world.link_frames(arm)
            assert np.abs(pos - frames[arm, :, :3, 3]).max() < 1e-5


def test_singular_configuration_gives_finite_gradient():
    robot = get_robot("iiwa")
    q = np.zeros((1, robot.dof))  # arm stretched straight up: J Jᵀ is singular
    state = K.compute_state(robot.chain, np.eye(4)[None], q, q)
    assert state.manipulability[0] < 1e-6
    assert np.all(np.isfinite(state.manipulability_gradient))


@pytest.mark.skipif(not K.kernels.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_compiled_kernel_equals_the_numpy_reference(name):
    robot, bases, q = _samples(name)
    fast = K.compute_state(robot.chain, bases, q, q)
    ref = K.compute_state_numpy(robot.chain, bases, q, q)
    for field in ("origins", "axes", "ee", "jacobian", "manipulability", "manipulability_gradient"):
        np.testing.assert_allclose(getattr(fast, field), getattr(ref, field), rtol=1e-12, atol=1e-12, err_msg=field)


def _rotation(rng) -> np.ndarray:
    """A random 4×4 rotation (no translation)."""
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    P = np.eye(4)
    P[:3, :3] = Q
    return P


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_joints_about_any_axis_give_the_same_arm(name):
    """The same arm described with every joint frame turned by a random rotation P_k (axis
    P_k⁻¹z, offsets P_{k−1}⁻¹ O_k P_k, tool P_m⁻¹ T): the general-axis (Rodrigues) path must
    give the z-axis path's joint origins, world axes and tool point."""
    chain = get_robot(name).chain
    rng = np.random.default_rng(7)
    P = [_rotation(rng) for _ in range(chain.dof)]
    inv = [np.linalg.inv(p) for p in P]
    offsets = np.array([chain.offsets[k] @ P[k] if k == 0 else inv[k - 1] @ chain.offsets[k] @ P[k] for k in range(chain.dof)])
    axes = np.array([(inv[k][:3, :3] @ np.array([0.0, 0.0, 1.0])) for k in range(chain.dof)])
    turned = K.Chain(chain.joint_names, offsets, axes, inv[-1] @ chain.tool)
    assert chain.z_axes and not turned.z_axes
    bases = _random_bases(rng, 3)
    q = rng.uniform(-2.0, 2.0, (3, chain.dof))
    f0, a0, t0 = K.forward(chain, bases, q)
    f1, a1, t1 = K.forward(turned, bases, q)
    np.testing.assert_allclose(f1[..., :3, 3], f0[..., :3, 3], atol=1e-12)
    np.testing.assert_allclose(a1, a0, atol=1e-12)
    np.testing.assert_allclose(t1, t0, atol=1e-12)


@pytest.mark.parametrize("shape", [(4, 7, 3), (100, 7, 3)])  # the einsum branch and the component branch
def test_cross_is_numpys_cross_product(shape):
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=shape), rng.normal(size=shape)
    np.testing.assert_allclose(K.cross(a, b), np.cross(a, b), atol=1e-14)
    np.testing.assert_allclose(K.cross(a, b[0, 0]), np.cross(a, b[0, 0]), atol=1e-14)  # broadcasting


def test_one_exactly_singular_arm_leaves_the_others_inverse_exact():
    """numpy's batched inverse fails for the whole batch when one J Jᵀ is singular; the
    adjugate fallback must still give the regular arms their true inverse (and the singular
    one zeros)."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(3, 3, 7))
    J[1] = 0.0
    J[1, 0] = rng.normal(size=7)  # rank 1: J Jᵀ exactly singular
    J[1, 1] = 2.0 * J[1, 0]
    mu, M_inv = K.manipulability(J)
    assert mu[1] == 0.0 and np.all(M_inv[1] == 0.0)
    for i in (0, 2):
        M = J[i] @ J[i].T
        np.testing.assert_allclose(M_inv[i], np.linalg.inv(M), rtol=1e-9, atol=1e-12)
        assert mu[i] == pytest.approx(np.sqrt(np.linalg.det(M)), rel=1e-12)
