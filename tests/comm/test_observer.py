"""The neighbour-only reference observer and ``qp_observer`` (docs/maths.md, beyond the patent)."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.comm.observer import advance, initial_estimate, observer_step, predict
from coop_marl.task.topology import build_graph, observer_modes

MOVING = ["ring4", "panda4", "star6", "grid9", "obstacles6", "mismatch4"]
#: written for this test, none of the bundled ones: five Pandas on a line graph, informed at one
#: end (four hops to the far arm), a circle reference.
PANDA_LINE5 = dict(robot="panda", num_arms=5, layout={"kind": "line", "spacing": 0.9}, topology="line",
                   informed=[0], reference={"kind": "circle", "radius": 0.08, "period": 20.0, "height": 0.45},
                   max_cycles=600)


def episode(env, policy, seed=0):
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    errors, violations, min_dist = [], 0, np.inf
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        errors.append([infos[a]["tracking_error"] for a in env.possible_agents])
        for i in infos.values():
            violations += i["joint_limit_violation"] + i["velocity_limit_violation"]
            min_dist = min(min_dist, i["min_obstacle_distance"])
    return np.array(errors), violations, min_dist


@pytest.mark.parametrize("name, overrides", [(n, {}) for n in MOVING] + [("ring4", PANDA_LINE5)],
                         ids=[*MOVING, "panda_line5"])
def test_qp_observer_tracks_a_moving_reference_below_a_millimetre(name, overrides):
    results = {}
    for pol in ("qp", "qp_observer"):
        env = coop_marl.parallel_env(name, **overrides)
        errors, violations, min_dist = episode(env, policies.make(pol, env))
        tail = errors[int(0.8 * len(errors)):]
        results[pol] = tail.mean(axis=0).max()  # the worst arm's mean over the last 20%
        assert violations == 0 and min_dist >= env.scenario.gains.d_safe, pol
    assert results["qp_observer"] < 1e-3, results
    assert results["qp"] > 10 * results["qp_observer"], results  # the lag the observer removes


def test_the_estimates_follow_the_reference_and_informed_arms_measure_it():
    env = coop_marl.parallel_env("grid9", max_cycles=400)
    policy = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=1)
    for _ in range(400):
        obs, *_ = env.step(policy(obs))
    r_d, v_d = env.reference(env.system.t)
    for a in env.possible_agents:
        est = env.local_view(a).reference_estimate
        np.testing.assert_allclose(est[0], r_d, atol=2e-5)
        np.testing.assert_allclose(est[1], v_d, atol=1e-4)
    informed = env.local_view("arm_4")
    assert np.array_equal(informed.reference_estimate[0], r_d) and np.array_equal(informed.reference_estimate[1], v_d)


def test_observations_carry_the_exchanged_estimates():
    env = coop_marl.parallel_env("star6")
    policy = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(policy(obs))
    L = env.obs_layout
    for a in env.possible_agents:
        view, o = env.local_view(a), obs[a]
        est = view.reference_estimate
        np.testing.assert_allclose(o[L["estimate_error"]], est[0] - view.delta, atol=1e-6)
        np.testing.assert_allclose(o[L["estimate_velocity"]], est[1], atol=1e-6)
        rel = o[L["neighbor_estimate"]].reshape(-1, 3)
        rel_v = o[L["neighbor_estimate_velocity"]].reshape(-1, 3)
        mask = o[L["neighbor_mask"]]
        for k, theirs in enumerate(view.neighbor_estimates.values()):
            assert mask[k] == 1
            np.testing.assert_allclose(rel[k], theirs[0] - est[0], atol=1e-6)
            np.testing.assert_allclose(rel_v[k], theirs[1] - est[1], atol=1e-6)
        assert np.all(rel[len(view.neighbor_estimates):] == 0) and mask[len(view.neighbor_estimates):].sum() == 0


# --- locality -------------------------------------------------------------------------------
def test_the_estimate_update_reads_only_neighbours():
    topo = build_graph("ring", 6)
    A_off = topo.adjacency.astype(float) - np.eye(6)
    rng = np.random.default_rng(0)
    est, received = rng.normal(size=(6, 3, 3)), rng.normal(size=(6, 3, 3))
    base = observer_step(est, received, A_off, 1.0, 0.02)
    far = received.copy()
    far[3] += 1.0  # arm_3 is no neighbour of arm_0 on a ring of 6
    assert np.array_equal(observer_step(est, far, A_off, 1.0, 0.02)[0], base[0])
    near = received.copy()
    near[1, 1] += 1.0  # a neighbour's velocity estimate
    assert np.abs(observer_step(est, near, A_off, 1.0, 0.02)[0] - base[0]).max() > 1e-3


def test_the_command_of_qp_observer_reads_only_neighbours():
    """ring4: arm_2 is not a neighbour of arm_0, arm_1 is."""
    env = coop_marl.parallel_env("ring4")
    policy = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, *_ = env.step(policy(obs))
    make = lambda: policies.make("qp_observer", env, warm_start=False).controllers["arm_0"]
    base = make().command(env.local_view("arm_0"))[0]
    env.set_arm_state("arm_2", env.world.q[2] + 0.3)
    assert np.array_equal(make().command(env.local_view("arm_0"))[0], base)
    env.set_arm_state("arm_1", env.world.q[1] + 0.3)
    assert np.abs(make().command(env.local_view("arm_0"))[0] - base).max() > 1e-3


def test_the_command_uses_the_estimate_and_its_feedforward():
    """d = v̂ + (dt/2) â + c0 · consensus towards r̂ (the equality the QP meets)."""
    from coop_marl.control.terms import observer_equality

    env = coop_marl.parallel_env("ring4")
    policy = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(policy(obs))
    view = env.local_view("arm_2")
    est, c0, dt = view.reference_estimate, view.gains.c0, view.dt
    known = [view.delta, *view.neighbor_deltas.values(), est[0]]
    expected = est[1] + 0.5 * dt * est[2] + c0 * (np.mean(known, axis=0) - view.delta)
    np.testing.assert_allclose(observer_equality(view, c0).d, expected, rtol=1e-12, atol=1e-15)
    u, report = policy.controllers["arm_2"].command(view)
    assert report.status == "optimal"
    np.testing.assert_allclose(view.jacobian @ u, expected, atol=1e-7)


# --- stability ------------------------------------------------------------------------------
@pytest.mark.parametrize("kind, n, informed", [("ring", 6, [0]), ("line", 8, [0]), ("star", 6, [1]), ("grid", 9, [4])])
def test_the_error_decays_at_the_rate_of_the_slowest_observer_mode(kind, n, informed):
    """Static reference, zero initial velocity: e ← M e exactly, rate max|1 − g λ|."""
    topo = build_graph(kind, n)
    A = topo.adjacency.astype(float)
    rho = np.zeros(n)
    rho[informed] = 1
    A_off = A - np.eye(n)
    gain = 0.8
    modes = observer_modes(A, rho)
    rate = np.max(np.abs(1 - gain * modes))
    est = initial_estimate(np.random.default_rng(1).normal(size=(n, 3)))
    est[informed] = 0.0  # the reference is the origin
    errors = []
    for _ in range(60):
        est = observer_step(est, est, A_off, gain, 0.02)
        est[informed] = 0.0
        errors.append(np.abs(est[:, 0]).max())
    measured = (errors[-1] / errors[-21]) ** (1 / 20)
    assert measured == pytest.approx(rate, rel=0.02), (measured, rate)


def test_a_gain_beyond_the_bound_diverges_and_is_refused_at_load_time():
    topo = build_graph("complete", 6)
    A, rho = topo.adjacency.astype(float), np.eye(6)[0]
    lam = observer_modes(A, rho)[-1]
    A_off = A - np.eye(6)

    def growth(gain):
        est = initial_estimate(np.random.default_rng(0).normal(size=(6, 3)))
        est[0] = 0.0
        for _ in range(200):
            est = observer_step(est, est, A_off, gain, 0.02)
            est[0] = 0.0
        return np.abs(est).max()

    assert growth(0.98 * 2 / lam) < 1.0 < growth(1.02 * 2 / lam)
    kw = dict(topology="complete", num_arms=6, layout={"kind": "circle", "radius": 1.5})
    coop_marl.load_scenario("ring4", observer={"gain": 0.98 * 2 / lam}, **kw)
    with pytest.raises(coop_marl.ScenarioError, match=r"observer.gain = .* is unstable at the start: g·λ_max = .* must be < 2"):
        coop_marl.load_scenario("ring4", observer={"gain": 1.02 * 2 / lam}, **kw)
    with pytest.raises(coop_marl.ScenarioError, match="observer.gain = 0.0 must be > 0"):
        coop_marl.load_scenario("ring4", observer={"gain": 0.0})


@pytest.mark.parametrize("kind, n", [("ring", 12), ("grid", 30), ("random", 60), ("line", 900), ("grid", 1200)])
def test_the_largest_observer_mode_from_neighbour_lists_is_the_dense_one(kind, n, monkeypatch):
    """largest_observer_mode (neighbour lists; Lanczos over a sparse matrix from SPARSE_MODES_FROM
    modes) against every eigenvalue of the dense matrix, with informed arms and arms gone."""
    from coop_marl.task import topology as T

    topo = build_graph(kind, n, p=0.1, seed=3) if kind == "random" else build_graph(kind, n)
    rng = np.random.default_rng(n)
    rho = (rng.uniform(size=n) < 0.1).astype(int)
    A = topo.adjacency.astype(float)
    gone = rng.choice(n, size=max(1, n // 20), replace=False)  # arms that left: no links
    A[gone, :] = A[:, gone] = 0.0
    np.fill_diagonal(A, 1.0)
    neighbors = [tuple(np.flatnonzero(A[i] - np.eye(n)[i]).tolist()) for i in range(n)]
    dense = observer_modes(A, rho)[-1]
    assert T.largest_observer_mode(neighbors, rho) == pytest.approx(dense, rel=1e-9, abs=1e-12)
    monkeypatch.setattr(T, "SPARSE_MODES_FROM", 2)  # the sparse path on the small graphs too
    assert T.largest_observer_mode(neighbors, rho) == pytest.approx(dense, rel=1e-8, abs=1e-12)
    assert T.largest_observer_mode([()] * 3, np.zeros(3)) == 0.0  # nobody linked: no mode


def test_a_many_arm_scenario_s_gain_is_checked_from_its_neighbour_lists():
    """1,000 arms on a line, every tenth informed: λ_max 1.31 (→ 4/3 on long stretches: degree 2), so g = 1.4 is stable
    and g = 1.6 is refused; the check takes the sparse path (no N×N table)."""
    kw = dict(num_arms=1000, informed=list(range(0, 1000, 10)))
    coop_marl.load_scenario("line100", observer={"gain": 1.4}, **kw)
    with pytest.raises(coop_marl.ScenarioError, match=r"observer.gain = 1.6 is unstable at the start: g·λ_max = 2\.0\d must be < 2"):
        coop_marl.load_scenario("line100", observer={"gain": 1.6}, **kw)


def test_the_prediction_is_exact_for_constant_acceleration():
    est = np.zeros((1, 3, 3))
    est[0] = [[1.0, 2.0, 3.0], [0.5, -1.0, 0.0], [2.0, 0.0, -4.0]]
    dt = 0.1
    out = predict(est, dt)[0]
    np.testing.assert_allclose(out[0], est[0, 0] + dt * est[0, 1] + 0.5 * dt**2 * est[0, 2])
    np.testing.assert_allclose(out[1], est[0, 1] + dt * est[0, 2])
    np.testing.assert_array_equal(out[2], est[0, 2])


# --- the message path and the episode state -----------------------------------------------------
def test_delay_and_noise_reach_the_exchanged_estimates():
    env = coop_marl.parallel_env("ring4", events=[{"kind": "delay", "step": 5, "delay": 3}])
    policy = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    own = []
    for _ in range(12):
        obs, *_ = env.step(policy(obs))
        own.append(env.local_view("arm_1").reference_estimate.copy())
    heard = env.local_view("arm_0").neighbor_estimates["arm_1"]
    assert np.array_equal(heard, own[-4]) and not np.array_equal(heard, own[-1])
    noisy = coop_marl.parallel_env("ring4", events=[{"kind": "noise", "step": 2, "sigma": 0.01}])
    obs, _ = noisy.reset(seed=0)
    for _ in range(3):
        obs, *_ = noisy.step({a: np.zeros(7) for a in noisy.agents})
    diff = noisy.local_view("arm_0").neighbor_estimates["arm_1"] - noisy.local_view("arm_1").reference_estimate
    assert 1e-4 < np.abs(diff).max() < 0.1


def test_save_restore_and_seeded_replay_include_the_estimates():
    env = coop_marl.parallel_env("faults8", max_cycles=60, events=[{"kind": "noise", "step": 2, "sigma": 0.001}])
    policy = policies.make("qp_observer", env)

    def roll(k):
        nonlocal obs
        out = []
        for _ in range(k):
            obs, *_ = env.step(policy(obs))
            out.append(np.stack([env.local_view(a).reference_estimate for a in env.possible_agents]))
        return out

    obs, _ = env.reset(seed=3)
    roll(10)
    token, saved_obs = env.save_state(), obs
    first = roll(20)
    env.restore_state(token)
    obs = saved_obs
    second = roll(20)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    obs, _ = env.reset(seed=3)
    replay = roll(30)
    assert all(np.array_equal(a, b) for a, b in zip(replay[10:], first))


def test_faults8_an_arm_that_joins_learns_the_reference():
    env = coop_marl.parallel_env("faults8")
    policy = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    join = next(ev.at_step(env.scenario.dt) for ev in env.scenario.events if ev.kind == "join")
    errors = []
    while env.agents:
        obs, *_ = env.step(policy(obs))
        if env.system.steps >= join:
            errors.append(np.linalg.norm(env.local_view("arm_7").reference_estimate[0] - env.reference(env.system.t)[0]))
    errors = np.array(errors)
    assert errors[0] > 1e-2  # it starts from its own δ, knowing nothing
    within = int(2.0 / env.scenario.dt)
    assert errors[within:].max() < 1e-6


@pytest.mark.parametrize("aged", [False, True])
def test_the_compiled_advance_equals_the_numpy_reference(monkeypatch, aged):
    import coop_marl.comm.observer as obs_mod

    if obs_mod._advance_loop is None:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(4)
    tables = coop_marl.parallel_env("faults8").comm
    n, d = tables.slots.shape
    rows = 11  # messages held in rows that the slots index (several slots may read one row)
    args = dict(est=rng.normal(size=(n, 3, 3)), heard=rng.normal(size=(rows, 3, 3)), index=rng.integers(0, rows, size=(n, d)),
                ages=rng.integers(0, 9, size=rows) if aged else None, slot_mask=tables.slot_mask, gain=0.7, dt=0.02,
                informed=tables.rho.astype(bool), active=np.array([True] * 5 + [False] + [True] * 2),
                delta=rng.normal(size=(n, 3)), r_d=rng.normal(size=3), v_d=rng.normal(size=3), accel=rng.normal(size=3))
    fast = obs_mod.advance(**args)
    monkeypatch.setattr(obs_mod, "_advance_loop", None)
    ref = obs_mod.advance(**args)
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    assert np.array_equal(ref[5], np.stack([args["delta"][5], np.zeros(3), np.zeros(3)]))  # absent: knows nothing
    assert np.array_equal(ref[0], np.stack([args["r_d"], args["v_d"], args["accel"]]))  # informed: measures


def test_the_slot_form_equals_the_weight_matrix_form_on_an_ideal_channel():
    """advance over neighbour slots with every message one step old is observer_step's
    (A − I) form: the same update written two ways."""
    rng = np.random.default_rng(5)
    tables = coop_marl.parallel_env("grid9").comm
    n, d = tables.slots.shape
    est, sent = rng.normal(size=(n, 3, 3)), rng.normal(size=(n, 3, 3))
    none = np.zeros(n, dtype=bool)
    out = advance(est, sent, tables.slots, None, tables.slot_mask, 0.8, 0.02, none, ~none, np.zeros((n, 3)), np.zeros(3),
                  np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(out, observer_step(est, sent, tables.A_off, 0.8, 0.02), rtol=1e-12, atol=1e-12)


def test_a_message_predicted_over_its_age_is_the_constant_acceleration_motion():
    """With ages, a neighbour's estimate sent k steps ago counts as F((k + 1) dt) x̃: on a
    reference of constant acceleration the prediction is exact, so an arm whose neighbours all
    hold the truth of k steps ago lands on the truth now; without ages it lags."""
    dt, k = 0.02, 7
    acc = np.array([0.3, -0.2, 0.1])

    def truth(t):
        return np.stack([0.5 * acc * t * t + 0.1, acc * t, acc])

    t = 1.0
    heard = np.stack([truth(t - dt - k * dt)] * 2)  # one arm, two slots, both k steps old
    mask = np.ones((1, 2), dtype=bool)
    args = (np.array([truth(t - dt)]), heard, np.array([[0, 1]]))
    rest = (mask, 1.0, dt, np.zeros(1, dtype=bool), np.ones(1, dtype=bool), np.zeros((1, 3)), np.zeros(3), np.zeros(3),
            np.zeros(3))
    aware = advance(*args, np.full(2, k), *rest)
    np.testing.assert_allclose(aware[0], truth(t), atol=1e-12)
    blind = advance(*args, None, *rest)
    assert np.abs(blind[0, 0] - truth(t)[0]).max() > 1e-3
