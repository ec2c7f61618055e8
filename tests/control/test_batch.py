"""The compiled pass over every arm (coop_marl.control.batch) against the per-arm reference path:
the same commands to round-off and the same status codes, on random and bundled states, with
elastic and failed solves among them; daqp from compiled code is the binding bit for bit."""

from __future__ import annotations

import dataclasses

import daqp
import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.control import native
from coop_marl.control.batch import batch_unavailable
from coop_marl.control.controller import QP_STATUS
from coop_marl.control.projection import PROJECTION_STATUS, Projection
from coop_marl.control.terms import Term, configured_terms
from coop_marl.errors import PolicyError

pytestmark = pytest.mark.skipif(native.NATIVE is None, reason=f"the compiled pass is off here: {native.UNAVAILABLE}")

TOL = 1e-9


def _random_qp(rng, n=7, n_eq=3, n_in=6, infeasible=False):
    A = rng.normal(size=(n_eq + n_in, n))
    lo, hi = -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
    d = rng.normal(size=n_eq) * (5.0 if infeasible else 0.3)
    h = rng.normal(size=n_in) - (50.0 if infeasible else -1.0)
    upper = np.concatenate([hi, d, h])
    lower = np.concatenate([lo, d, np.full(n_in, -1e30)])
    sense = np.concatenate([np.zeros(n, np.int32), np.full(n_eq, 5, np.int32), np.zeros(n_in, np.int32)])
    return np.eye(n), rng.normal(size=n), np.ascontiguousarray(A), upper, lower, sense


def test_compiled_daqp_call_is_the_binding_bit_for_bit():
    rng = np.random.default_rng(0)
    lib = native.NATIVE
    flags = set()
    for trial in range(300):
        H, f, A, upper, lower, sense = _random_qp(rng, n_eq=trial % 4, n_in=trial % 7, infeasible=trial % 5 == 0)
        if trial % 3 == 0:
            B = rng.normal(size=(7, 7))
            H = np.eye(7) + B @ B.T
        x_ref, _, flag_ref, _ = daqp.solve(H, f, A, upper, lower, sense)
        x, lam = np.empty(7), np.empty(len(upper))
        flag = native.quadprog(lib.address, lib.settings, H, f, A, len(A), upper, lower, sense, x, lam,
                               np.zeros(10, np.int64), np.zeros(8, np.int64))
        assert flag == flag_ref
        flags.add(int(flag))
        if flag == 1:
            np.testing.assert_array_equal(x, x_ref)
    assert 1 in flags and min(flags) < 0  # optimal and infeasible problems both seen


def _random_states(env, rng, count, spread=1.0):
    """``count`` steps of the env from random joint states (every arm moved), as views of a step."""
    env.reset(seed=int(rng.integers(1 << 30)))
    lower, upper = env.robot.lower_array, env.robot.upper_array
    home = np.asarray(env.robot.home)
    for _ in range(count):
        for a in env.agents:
            q = np.clip(home + spread * rng.uniform(-1, 1, len(home)) * (upper - lower) / 2, lower, upper)
            env.set_arm_state(a, q)
        yield


def _compare_qp(env, name, states, **kw):
    fast = policies.make(name, env, **kw)
    ref = policies.make(name, env, batched=False, **kw)
    assert fast.batch is not None and ref.batch is None
    seen = set()
    for _ in states:
        obs = {a: None for a in env.agents}
        a, b = fast(obs), ref(obs)
        fr, rr = fast.last_reports, ref.last_reports
        assert a.keys() == b.keys() == set(env.agents)
        for k in a:
            np.testing.assert_allclose(a[k], b[k], rtol=0, atol=TOL, err_msg=f"{name} {k}")
            assert fr[k].status == rr[k].status, (name, k, fr[k], rr[k])
            assert fr[k].slack == pytest.approx(rr[k].slack, abs=TOL)
            seen.add(rr[k].status)
    return seen


@pytest.mark.parametrize("name,kw", [("qp", {}), ("qp_observer", {}), ("qp_minnorm", {}), ("qp_central", {}),
                                     ("qp_aware", {}), ("qp", {"feedforward": True}), ("qp", {"manipulability": "log"})])
def test_batched_commands_equal_the_reference_on_random_states(name, kw):
    """crossing4 from random configurations near home with stiff obstacle rows (κ2 = 20): arms
    near the spheres and each other, some closer than d_safe (strict, elastic and failed solves)."""
    env = coop_marl.parallel_env("crossing4")
    seen = _compare_qp(env, name, _random_states(env, np.random.default_rng(1), 30, spread=0.05), kappa2=20.0, **kw)
    assert seen == set(QP_STATUS), seen


def test_batched_commands_equal_the_reference_among_moving_obstacles():
    env = coop_marl.parallel_env("obstacles6")
    seen = _compare_qp(env, "qp_observer", _random_states(env, np.random.default_rng(2), 30, spread=0.2))
    assert {"optimal", "elastic"} <= seen


@pytest.mark.parametrize("scenario,name", [("faults8", "qp"), ("faults8", "qp_observer"), ("late6", "qp_aware"),
                                           ("lossy6", "qp_event"), ("sparse6", "qp_aware"), ("star6", "qp_central")])
def test_batched_episodes_follow_the_reference(scenario, name):
    """Bundled episodes (leaving and joining arms, delays, loss, a rate limit): the compiled
    pass's commands at every state the reference path visits."""
    env = coop_marl.parallel_env(scenario, max_cycles=250)
    fast, ref = policies.make(name, env), policies.make(name, env, batched=False)
    obs, _ = env.reset(seed=3)
    fast.reset(3)
    ref.reset(3)
    steps = 0
    while env.agents:
        a, b = fast(obs), ref(obs)
        for k in b:
            np.testing.assert_allclose(a[k], b[k], rtol=0, atol=TOL)
            assert fast.last_reports[k].status == ref.last_reports[k].status
        obs, *_ = env.step(b)
        steps += 1
    assert steps == 250


def test_batched_infos_are_the_reference_keys_and_codes():
    env = coop_marl.parallel_env("obstacles6", max_cycles=30)
    for batched in (None, False):
        policy = policies.make("qp", env, batched=batched)
        obs, _ = env.reset(seed=0)
        obs, _, _, _, infos = env.step(policy(obs))
        for a, info in infos.items():
            assert info["qp_status"] == QP_STATUS.index(policy.last_reports[a].status)
            assert isinstance(info["qp_status"], int) and info["qp_solve_time"] > 0
            assert info["qp_slack"] == policy.last_reports[a].slack


def test_projection_pass_equals_the_reference():
    env = coop_marl.parallel_env("crossing4")
    g = dataclasses.replace(env.scenario.gains, kappa2=20.0)
    fast, ref = Projection(g), Projection(g, batched=False)
    assert fast.batch is not None and ref.batch is None
    rng = np.random.default_rng(4)
    vmax = env.robot.velocity_array
    seen = set()
    for _ in _random_states(env, rng, 40, spread=0.05):
        agents = list(env.agents)
        wanted = rng.uniform(-1.3, 1.3, (len(agents), len(vmax))) * vmax * rng.uniform(0, 1, (len(agents), 1))
        for x, y in zip(fast.project(env, agents, wanted), ref.project(env, agents, wanted)):
            np.testing.assert_allclose(x.u, y.u, rtol=0, atol=TOL)
            assert (x.status, x.moved) == (y.status, y.moved)
            assert x.correction == pytest.approx(y.correction, abs=TOL)
            seen.add(y.status)
    assert seen == set(PROJECTION_STATUS), seen


def test_residual_and_scratch_wrappers_step_as_the_reference():
    from coop_marl.learning.wrappers import ResidualWrapper

    rng = np.random.default_rng(5)
    for base, scale in (("qp", 0.2), ("qp_observer", 0.5), ("zero", 1.0)):
        envs = [ResidualWrapper(coop_marl.parallel_env("obstacles6", max_cycles=60), base=base, scale=scale) for _ in range(2)]
        ref = envs[1]
        ref.adapter.projection = Projection(ref.env.unwrapped.scenario.gains, batched=False)
        if base != "zero":
            ref.adapter.base = policies.make(base, ref.env, batched=False)
        obs = [e.reset(seed=7)[0] for e in envs]
        while envs[0].agents:
            actions = {a: rng.uniform(-1, 1, 7) for a in envs[0].agents}
            out = [e.step(actions) for e in envs]
            for a in out[1][0]:
                np.testing.assert_allclose(out[0][0][a], out[1][0][a], rtol=0, atol=1e-6)  # float32 observations
                assert out[0][4][a]["projection_status"] == out[1][4][a]["projection_status"]
            obs = [o[0] for o in out]
        assert obs[0].keys() == obs[1].keys()


def test_the_reference_path_stands_where_the_pass_cannot():
    env = coop_marl.parallel_env("ring4")
    assert policies.make("qp", env, solver="osqp").batch is None
    assert policies.make("qp", env, warm_start=True).batch is None
    with pytest.raises(PolicyError, match="solver 'osqp'"):
        policies.make("qp", env, solver="osqp", batched=True)
    assert Projection(env.scenario.gains, solver="osqp").batch is None

    class Nudge(Term):  # an extra objective: the pass does not implement it
        name, kind = "_nudge_for_test", "objective"

        @classmethod
        def configure(cls, gains, variant):
            return None

    gains = env.scenario.gains
    terms = configured_terms(gains) + (Nudge(),)
    assert "bundled four" in batch_unavailable(terms, "daqp", None, {})
    assert batch_unavailable(configured_terms(gains), "daqp", None, {}) == ""
    from coop_marl.control.terms.base import TERMS

    TERMS.pop("_nudge_for_test")


def test_policies_sharing_an_env_share_the_step_rows_whoever_builds_them_first():
    """The step's safety rows are built once, by whichever pass comes first (here Π, then two QP
    policies and Π of other gains): each reads them and answers as the reference."""
    env = coop_marl.parallel_env("obstacles6", max_cycles=40)
    g = env.scenario.gains
    pi, pi_other = Projection(g), Projection(dataclasses.replace(g, kappa2=9.0))
    qp, observer = policies.make("qp", env), policies.make("qp_observer", env)
    refs = policies.make("qp", env, batched=False), policies.make("qp_observer", env, batched=False)
    ref_other = Projection(dataclasses.replace(g, kappa2=9.0), batched=False)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    while env.agents:
        agents = list(env.agents)
        wanted = rng.uniform(-1, 1, (len(agents), 7)) * env.robot.velocity_array
        pi.project(env, agents, wanted)  # builds the rows of this step
        for fast, ref in zip((qp, observer), refs):
            a, b = fast(obs), ref(obs)
            for k in b:
                np.testing.assert_allclose(a[k], b[k], rtol=0, atol=TOL)
                assert fast.last_reports[k].status == ref.last_reports[k].status
        for x, y in zip(pi_other.project(env, agents, wanted), ref_other.project(env, agents, wanted)):
            np.testing.assert_allclose(x.u, y.u, rtol=0, atol=TOL)
        obs, *_ = env.step(b)


def test_a_step_s_safety_rows_have_its_pair_count_as_it_changes():
    """The buffers' views are kept while a step's proximity pair count K is the last one's, and
    follow it when it changes (also past the buffers' capacity)."""
    from coop_marl.control.batch import _Buffers

    buffers = _Buffers()
    for k in (3, 3, 5, 0, 5, 40, 2):
        rows = buffers.rows_for(4, 7, k)
        assert rows.G.shape == (k, 7) and rows.h.shape == rows.keep.shape == rows.order.shape == (k,)
        assert rows.box.shape == (4, 2, 7) and rows.start.shape == (5,) and rows.start[0] == 0
    assert buffers.rows_for(4, 7, 2) is rows  # the same count: the same views
    assert buffers.rows_for(6, 7, 2).box.shape == (6, 2, 7)  # other arms: other buffers


def test_batched_takes_true_false_or_none_only():
    env = coop_marl.parallel_env("ring4")
    with pytest.raises(PolicyError, match=r"batched = 'yes'; expected True \(the compiled pass\), False"):
        policies.make("qp", env, batched="yes")
    with pytest.raises(ValueError, match=r"batched = 'no'; expected True"):
        Projection(env.unwrapped.scenario.gains, batched="no")
    assert policies.make("qp", env, batched=False).batch is None and Projection(env.unwrapped.scenario.gains, batched=True).batch is not None
