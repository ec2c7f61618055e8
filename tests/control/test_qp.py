"""The patent's distributed QP controller: the properties P1–P6 of docs/maths.md as measured facts."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.control.controller import QP_STATUS, DistributedQP
from coop_marl.control.solver import QPProblem, available_solvers, solve
from coop_marl.control.terms import consensus_equality, joint_box, obstacle_inequality

#: backends checked against each other (proxqp: see the note in coop_marl.control.solver)
BACKENDS = [s for s in ("daqp", "quadprog", "osqp", "clarabel", "piqp", "proxqp") if s in available_solvers()]


def run(env, policy, seed=0):
    """Roll out one episode; per step: infos of every agent."""
    obs, _ = env.reset(seed=seed)
    policy.reset()
    history = []
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        history.append(infos)
    return history


def series(history, key, agent=None):
    if agent is None:
        return np.array([[inf[key] for inf in step.values()] for step in history])
    return np.array([step[agent][key] for step in history])


def test_p1_static_reference_converges_at_the_predicted_rate():
    env = coop_marl.parallel_env("ring4", reference="static", max_cycles=900)
    history = run(env, policies.make("qp", env))
    err = series(history, "tracking_error")
    assert err[-1].max() < 1e-4, err[-1]
    # Fit the log of the worst error where the linear consensus dynamics dominate.
    worst = err.max(axis=1)
    t = np.arange(1, len(worst) + 1) * env.scenario.dt
    window = (worst < 1e-2) & (worst > 1e-6)
    slope = -np.polyfit(t[window], np.log(worst[window]), 1)[0]
    predicted = env.topology.consensus_rate(env.rho, env.scenario.gains.c0, env.scenario.dt)
    assert slope == pytest.approx(predicted, rel=0.05), (slope, predicted)
    assert all(s == QP_STATUS.index("optimal") for s in series(history[5:], "qp_status").ravel())


def test_p2_locality_of_the_command():
    """ring4: arm_2 is not a neighbour of arm_0, arm_1 is."""
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    make_qp = lambda: DistributedQP(env.scenario.gains, warm_start=False)
    base = make_qp().command(env.local_view("arm_0"))[0]
    q2 = env.world.q[2] + 0.3
    env.set_arm_state("arm_2", q2)
    assert np.array_equal(make_qp().command(env.local_view("arm_0"))[0], base)
    env.set_arm_state("arm_1", env.world.q[1] + 0.3)
    assert np.abs(make_qp().command(env.local_view("arm_0"))[0] - base).max() > 1e-3


def test_p4_manipulability_term_raises_mu_at_the_same_accuracy():
    env = coop_marl.parallel_env("ring4", reference="static", max_cycles=900)
    with_mu = run(env, policies.make("qp", env))
    without = run(env, policies.make("qp_minnorm", env))
    mu1, mu0 = series(with_mu, "manipulability").mean(), series(without, "manipulability").mean()
    assert mu1 > 1.05 * mu0, (mu1, mu0)
    assert series(with_mu, "tracking_error")[-1].max() < 1e-4
    assert series(without, "tracking_error")[-1].max() < 1e-4


OBSTACLES = [
    {"shape": "sphere", "size": [0.06], "position": [0.0, 0.0, 0.45], "motion": "circle", "radius": 0.35, "period": 6.0},
    {"shape": "box", "size": [0.05, 0.05, 0.05], "position": [0.3, 0.3, 0.5]},
]


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(scenario="ring4"),
        dict(scenario="ring4", robot="panda", num_arms=3, topology="line"),
        dict(scenario="ring4", obstacles=OBSTACLES, init={"q_noise": 0.4}),
        dict(scenario="ring4", robot="panda", obstacles=OBSTACLES[:1], physics="dynamic"),
    ],
    ids=["iiwa", "panda", "obstacles", "panda-obstacles-dynamic"],
)
def test_p5_no_limit_violation_and_no_intrusion(kwargs):
    scenario = kwargs.pop("scenario")
    env = coop_marl.parallel_env(scenario, max_cycles=300, **kwargs)
    d_safe = env.scenario.gains.d_safe
    for seed in range(2):
        history = run(env, policies.make("qp", env), seed=seed)
        assert not series(history, "joint_limit_violation").any()
        assert not series(history, "velocity_limit_violation").any()
        assert series(history, "min_obstacle_distance").min() >= d_safe - 1e-3
        q = env.world.q
        assert np.all(q >= env.robot.lower_array) and np.all(q <= env.robot.upper_array)
    if "obstacles" in kwargs:  # the obstacles did come within the influence distance
        dmin = series(history, "min_obstacle_distance").min()
        assert dmin < env.scenario.gains.d_influence


def _random_views(n=12):
    env = coop_marl.parallel_env("ring4", obstacles=OBSTACLES, init={"q_noise": 0.6})
    rng = np.random.default_rng(5)
    views = []
    for k in range(n):
        env.reset(seed=int(rng.integers(1 << 30)))
        for _ in range(int(rng.integers(0, 40))):
            env.step({a: rng.uniform(-0.5, 0.5, 7) for a in env.agents})
        views.append(env.local_view(f"arm_{k % 4}"))
    return views


def _strict_problem(view):
    qp = DistributedQP(view.gains)
    t = qp.stacked(view)
    G, h = (t.inequality.G, t.inequality.h) if len(t.inequality) else (None, None)
    return t, QPProblem(t.objective.P, t.objective.q, t.equality.C, t.equality.d, G, h, t.box.lower, t.box.upper)


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_agrees_and_satisfies_the_constraints(backend):
    for view in _random_views():
        t, problem = _strict_problem(view)
        with warnings.catch_warnings(record=True) as said:  # some backends (osqp, clarabel) warn of an infeasible problem
            warnings.filterwarnings("always", message=".*infeasible")  # (each of them; the suite's filters kept)
            ref = solve(problem, "daqp" if backend != "daqp" else ("quadprog" if "quadprog" in BACKENDS else "osqp"))
            sol = solve(problem, backend)
        assert sol.found == ref.found
        assert all("infeasible" in str(w.message).lower() for w in said), [str(w.message) for w in said]
        assert sol.found <= (not said)  # such a note only on a problem with no solution
        if not sol.found:
            continue
        x = sol.x
        assert np.abs(x - ref.x).max() < 1e-4
        assert np.abs(t.equality.C @ x - t.equality.d).max() < 1e-6
        assert np.all(x >= t.box.lower - 1e-6) and np.all(x <= t.box.upper + 1e-6)
        if len(t.inequality):
            assert np.all(t.inequality.G @ x <= t.inequality.h + 1e-6)


def test_commands_satisfy_their_own_constraints():
    for view in _random_views():
        qp = DistributedQP(view.gains)
        x, report = qp.command(view)
        t = qp.stacked(view)
        assert np.all(x >= t.box.lower) and np.all(x <= t.box.upper)
        if len(t.inequality):
            assert np.all(t.inequality.G @ x <= t.inequality.h + 1e-7)
        if report.status == "optimal":
            assert np.abs(t.equality.C @ x - t.equality.d).max() < 1e-7


def test_unreachable_reference_is_elastic_not_an_exception():
    # within reach of arm_0, out of reach for arm_2 on the far side of the ring
    env = coop_marl.parallel_env("ring4", reference={"kind": "static", "center": [1.6, 0.0, 0.6]}, max_cycles=150)
    history = run(env, policies.make("qp", env))
    status = series(history, "qp_status")
    assert (status[-50:, 2] == QP_STATUS.index("elastic")).all()
    assert np.all(series(history, "qp_slack")[-50:, 2] > 0)
    assert not series(history, "velocity_limit_violation").any()
    assert not series(history, "joint_limit_violation").any()
    assert not series(history, "velocity_limit_violation").any()


def test_tiny_velocity_limits_are_elastic_with_a_command_inside_the_box():
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    view = dataclasses.replace(env.local_view("arm_1"), velocity_limits=np.full(7, 1e-3))
    x, report = DistributedQP(view.gains).command(view)
    assert report.status == "elastic" and report.slack > 0
    assert np.all(np.isfinite(x)) and np.all(np.abs(x) <= 1e-3 + 1e-12)


def test_moving_reference_feedforward_lowers_the_informed_error():
    env = coop_marl.parallel_env("ring4", max_cycles=1500)
    plain = run(env, policies.make("qp", env, feedforward=False))
    ff = run(env, policies.make("qp", env, feedforward=True))
    half = slice(len(plain) // 2, None)  # after the initial transient
    e0 = series(plain[half], "tracking_error", "arm_0").mean()
    e1 = series(ff[half], "tracking_error", "arm_0").mean()
    assert e1 < 0.8 * e0, (e1, e0)  # measured: 17.8 mm against 25.7 mm


def test_centralised_baseline_hears_everyone():
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    view = env.local_view("arm_0", centralised=True)
    assert set(view.neighbor_deltas) == {"arm_1", "arm_2", "arm_3"} and view.reference is not None


def test_registry_and_errors():
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    for name in ("qp", "qp_minnorm", "qp_central", "zero", "random"):
        p = policies.make(name, env)
        acts = p(env.reset(seed=0)[0])
        assert set(acts) == set(env.agents)
    assert policies.make("qp_minnorm", env).gains.c1 == 0.0
    with pytest.raises(policies.PolicyError, match="unknown policy 'qq'"):
        policies.make("qq", env)
    with pytest.raises(policies.PolicyError, match=r"unknown QP keyword 'c7'; a QP policy takes \['solver'"):
        policies.make("qp", env, c7=1.0)
    with pytest.raises(policies.PolicyError, match=r"keywords 'kapa1' \(did you mean 'kappa1'\?\), 'solvr' \(did you mean 'solver'\?\)"):
        policies.make("qp_observer", env, solvr="daqp", kapa1=1.0)  # a misspelt argument is named as one, as a gain is
    with pytest.raises(policies.PolicyError, match=r"unknown qp_event keyword 'threshhold' \(did you mean 'threshold'\?\); "
                                                   r"qp_event takes \['threshold', 'horizon', 'boost', 'decay', 'retransmit'\], the QP policy's"):
        policies.make("qp_event", env, threshhold=0.01)  # its own keywords are named too
    assert policies.make("qp_event", env, threshold=0.02, kappa1=2.0).gains.kappa1 == 2.0
    with pytest.raises(policies.PolicyError, match=r"policy 'random' takes no keyword 'sed' \(did you mean 'seed'\?\); it takes \['seed'\]"):
        policies.make("random", env, sed=1)  # a PolicyError, not Python's TypeError
    with pytest.raises(policies.PolicyError, match=r"policy 'zero' takes no keyword 'foo'; it takes none"):
        policies.make("zero", env, foo=1)
    assert policies.make("random", env, seed=3).name == "random"
    with pytest.raises(coop_marl.ScenarioError, match="c0·dt"):
        policies.make("qp", env, c0=100.0)


def test_terms_are_what_the_spec_says():
    view = _random_views(2)[1]
    g = view.gains
    eq = consensus_equality(view, g.c0)
    known = [view.delta, *view.neighbor_deltas.values()] + ([view.reference] if view.rho else [])
    np.testing.assert_allclose(eq.d, g.c0 * (np.mean(known, axis=0) - view.delta))
    # a reference given in place of r_d (the observer's r̂_i) counts with weight 1, informed or not
    from coop_marl.control.terms.consensus import consensus_target

    for v in _random_views(4):
        stand_in = v.delta + np.array([0.3, -0.2, 0.1])
        mean = np.mean([v.delta, *v.neighbor_deltas.values(), stand_in], axis=0)
        np.testing.assert_allclose(consensus_target(v, 2.0, stand_in), 2.0 * (mean - v.delta), rtol=1e-12, atol=1e-15)
    assert {v.rho for v in _random_views(4)} == {0, 1}
    box = joint_box(view, g.kappa1, g.epsilon)
    lo, hi = view.joint_limits
    np.testing.assert_allclose(box.lower, np.maximum(g.kappa1 * (lo + g.epsilon - view.q), -view.velocity_limits))
    np.testing.assert_allclose(box.upper, np.minimum(g.kappa1 * (hi - g.epsilon - view.q), view.velocity_limits))
    # The obstacle rows on every random view that has any (test_numbers.py checks them where
    # avoidance is forced, with moving obstacles): −nᵀJ_c θ̇ ≤ κ2 (d − d_s) − nᵀv.
    with_rows = 0
    for v in _random_views():
        ineq = obstacle_inequality(v, g.kappa2, g.d_safe)
        points = [p for p in v.obstacle_points if np.any(p.normal @ p.jacobian)]
        assert len(ineq) == len(points)
        for row, h, p in zip(ineq.G, ineq.h, points):
            np.testing.assert_allclose(row, -(p.normal @ p.jacobian))
            assert h == pytest.approx(g.kappa2 * (p.distance - g.d_safe) - p.normal @ p.velocity)
        with_rows += len(points) > 0
    assert with_rows >= 1


def test_points_out_of_reach_or_on_the_base_give_no_row_and_stop_no_later_point():
    view = next(v for v in _random_views() if any(np.any(p.normal @ p.jacobian) for p in v.obstacle_points))
    g = view.gains
    real = next(p for p in view.obstacle_points if np.any(p.normal @ p.jacobian))
    far = dataclasses.replace(real, distance=g.d_influence + 0.05)  # beyond the influence distance
    base = dataclasses.replace(real, jacobian=np.zeros_like(real.jacobian))  # on a link no joint moves
    for points in ((far, real), (base, real), (far, base, real, far)):
        ineq = obstacle_inequality(dataclasses.replace(view, obstacle_points=points), g.kappa2, g.d_safe, g.d_influence)
        assert len(ineq) == 1, points  # the real point's row, whatever came before it
        np.testing.assert_allclose(ineq.G[0], -(real.normal @ real.jacobian))
        assert ineq.h[0] == pytest.approx(g.kappa2 * (real.distance - g.d_safe) - real.normal @ real.velocity)


def test_log_manipulability_variant_is_the_gradient_of_log_det():
    from coop_marl.control.terms import manipulability_objective

    view = _random_views(1)[0]
    yo = manipulability_objective(view, 2.0, "yoshikawa")
    lg = manipulability_objective(view, 2.0, "log")
    # ∂ ln det(J Jᵀ)/∂θ = 2 ∂ ln μ/∂θ = 2 (∂μ/∂θ) / μ
    np.testing.assert_allclose(lg.q, yo.q * 2.0 / view.manipulability)
    env = coop_marl.parallel_env("ring4", reference="static", max_cycles=900, gains={"c1": 0.05, "manipulability": "log", "c0": 10.0})
    history = run(env, policies.make("qp", env))
    assert series(history, "tracking_error")[-1].max() < 1e-4


def test_native_osqp_with_a_kept_workspace_agrees_with_daqp():
    if "osqp" not in BACKENDS:
        pytest.skip("osqp is not installed")
    workspace = {}
    shapes = set()
    for view in _random_views(16):
        t, problem = _strict_problem(view)
        ref = solve(problem, "daqp")
        x0 = None
        for _ in range(2):  # the second solve reuses the set-up solver and warm-starts
            sol = solve(problem, "osqp", initvals=x0, workspace=workspace)
            assert sol.found == ref.found
            if sol.found:
                assert np.abs(sol.x - ref.x).max() < 1e-4
                x0 = sol.x
        shapes.add(len(t.inequality))
    assert len(workspace) == len(shapes)  # one solver per problem shape
    env = coop_marl.parallel_env("ring4", obstacles=OBSTACLES, max_cycles=60)
    history = run(env, policies.make("qp", env, solver="osqp"))
    assert not series(history, "velocity_limit_violation").any()
    assert set(series(history, "qp_status").ravel()) <= {QP_STATUS.index("optimal"), QP_STATUS.index("elastic")}


def test_daqp_only_reads_its_inputs():
    """The kept buffers and the identity's writable twin rely on it (coop_marl.control.solver)."""
    import daqp

    rng = np.random.default_rng(3)
    n = 7
    for k in range(100):
        H, f, A = np.eye(n), rng.normal(size=n), rng.normal(size=(5, n))
        b = rng.normal(size=3)
        upper = np.concatenate([np.full(n, 0.3), b, rng.normal(size=2)])
        lower = np.concatenate([np.full(n, -0.3), b, np.full(2, -1e30)])
        sense = np.zeros(n + 5, dtype=np.int32)
        sense[n : n + 3] = 5
        inputs = (H, f, A, upper, lower, sense)
        before = [a.copy() for a in inputs]
        start = {"primal_start": rng.normal(size=n)} if k % 2 else {}
        daqp.solve(*inputs, **start)
        for a, a0 in zip(inputs, before):
            np.testing.assert_array_equal(a, a0)


def test_daqp_with_kept_buffers_gives_the_fresh_answer():
    workspace = {}
    views = _random_views(16)
    for view in views + views[::-1]:  # every shape again, with other numbers in its buffers
        t, problem = _strict_problem(view)
        fresh, kept = solve(problem, "daqp"), solve(problem, "daqp", workspace=workspace)
        assert kept.found == fresh.found
        if fresh.found:
            np.testing.assert_array_equal(kept.x, fresh.x)
        C, d = t.equality.C, t.equality.d
        elastic = dataclasses.replace(problem, P=problem.P + 1e3 * C.T @ C, q=problem.q - 1e3 * C.T @ d, A=None, b=None)
        np.testing.assert_array_equal(solve(elastic, "daqp", workspace=workspace).x, solve(elastic, "daqp").x)
    assert {key[2:] for key in workspace} >= {(3, 0), (0, 0)}  # strict and elastic shapes kept apart
    read_only = np.eye(7)
    read_only.setflags(write=False)  # any other read-only matrix is copied, not twinned
    _, problem = _strict_problem(views[0])
    np.testing.assert_array_equal(solve(dataclasses.replace(problem, P=read_only), "daqp").x, solve(problem, "daqp").x)


def test_joint_box_at_angles_inside_and_outside_the_margins():
    view = _random_views(1)[0]
    g = view.gains
    lo, hi = view.joint_limits
    rng = np.random.default_rng(11)
    for _ in range(50):  # from well inside to past the limits: every branch of the clip
        q = rng.uniform(lo - 0.3, hi + 0.3)
        q.setflags(write=False)
        box = joint_box(dataclasses.replace(view, q=q), g.kappa1, g.epsilon)
        vmax = view.velocity_limits
        np.testing.assert_allclose(box.lower, np.clip(g.kappa1 * (lo + g.epsilon - q), -vmax, vmax), rtol=0, atol=1e-15)
        np.testing.assert_allclose(box.upper, np.clip(g.kappa1 * (hi - g.epsilon - q), -vmax, vmax), rtol=0, atol=1e-15)
        assert np.all(box.lower <= box.upper)


def test_the_shared_no_obstacle_rows_are_read_only():
    """Every arm far from obstacles shares one (0, m) block: nobody may write into it."""
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    ineq = obstacle_inequality(env.local_view("arm_0"), 2.0, 0.05)
    assert len(ineq) == 0 and not ineq.G.flags.writeable and not ineq.h.flags.writeable


def test_log_manipulability_is_finite_at_a_singular_configuration():
    """μ = 0 (a singular arm): the log variant's gradient is floored, never inf or nan."""
    import dataclasses

    from coop_marl.control.terms import manipulability_objective

    view = dataclasses.replace(_random_views(1)[0], manipulability=0.0)
    q = manipulability_objective(view, 1.0, "log").q
    assert np.all(np.isfinite(q)) and np.abs(q).max() > 0


def test_the_compiled_pass_is_on_in_this_install():
    """The install's daqp is one whose C structs coop_marl.control.native binds (a newer daqp
    would silently put every QP policy on the per-arm path: this test says so instead)."""
    import os

    from coop_marl.control import native

    if os.environ.get("COOP_MARL_NO_NUMBA"):
        pytest.skip("numba switched off by COOP_MARL_NO_NUMBA")
    assert native.NATIVE is not None, native.UNAVAILABLE
    assert policies.make("qp", coop_marl.parallel_env("ring4")).batch is not None
