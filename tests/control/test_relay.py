"""qp_aware's relay (docs/network.md, "The relay"): the freshest reference sample carried to now by
its Taylor series, so that a constant delay leaves no steady lag; an informed arm's derivatives by
backward differences, dropped above a kink; the relay's columns only where messages can be late."""

from __future__ import annotations

import math

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.comm import observer
from coop_marl.comm.channel import MESSAGE_BYTES, RELAY_BYTES


def test_the_taylor_carry_is_exact_for_a_polynomial_of_degree_below_its_rows():
    rng = np.random.default_rng(0)
    k = 3 + observer.HIGH
    coef = rng.normal(size=(k, 3))  # r(t) = Σ_n coef[n] t^n / n!, degree k − 1
    def derivs(t):
        return np.array([[sum(coef[n, a] * t ** (n - m) / math.factorial(n - m) for n in range(m, k)) for a in range(3)]
                         for m in range(k)])
    for t0, tau in ((0.0, 0.3), (0.7, 1.6), (-0.2, 0.02)):
        np.testing.assert_allclose(observer.taylor(derivs(t0), np.array(tau)), derivs(t0 + tau), rtol=1e-12, atol=1e-12)
    # batched: one τ per state
    states = np.stack([derivs(0.1), derivs(0.5)])
    np.testing.assert_allclose(observer.taylor(states, np.array([0.2, 1.0])), np.stack([derivs(0.3), derivs(1.5)]), atol=1e-12)


def circle(t, R=0.1, w=0.3):
    """r, v and the derivatives of a circle of radius R at rate w [rad/s]."""
    out = []
    for m in range(3 + observer.HIGH):
        phase = w * t + m * math.pi / 2
        out.append(R * w ** m * np.array([math.cos(phase), math.sin(phase), 0.0]))
    return np.array(out)


def test_an_informed_arm_s_differences_give_the_reference_s_derivatives():
    dt, last, prev_v = 0.02, None, circle(0.0)[1]
    for step in range(12):
        t = step * dt
        c = circle(t)
        measured = np.stack([c[0], c[1], (c[1] - prev_v) / dt if step else np.zeros(3)])
        sample, peaks, known = observer.differences(measured, last, dt)
        last, prev_v = (sample, peaks, known), c[1]
    assert known == 1 + observer.HIGH
    # a backward difference of order m lags by about (m − 1)·dt/2: compare there
    for m in range(2, 3 + observer.HIGH):
        lagged = circle(t - (m - 1) * dt / 2)[m]
        np.testing.assert_allclose(sample[m], lagged, atol=2e-3 * np.abs(lagged).max())


def test_a_kink_drops_the_differences_above_it_and_they_come_back():
    dt = 0.02
    v = np.array([0.03, 0.0, 0.0])
    r = np.zeros(3)
    last = None
    for _ in range(8):  # a straight line at 3 cm/s: every row from a up is known (and 0)
        sample, peaks, known = observer.differences(np.stack([r, v, np.zeros(3)]), last, dt)
        last, r = (sample, peaks, known), r + dt * v
    assert known == 1 + observer.HIGH
    turned = np.array([0.0, 0.03, 0.0])  # a waypoint's corner: ṙ_d turns by 90° in one step
    sample, peaks, known = observer.differences(np.stack([r, turned, (turned - v) / dt]), last, dt)
    assert known == 0 and np.all(sample[2:] == 0.0)  # no acceleration spike of 2 m/s², nothing above it
    last = (sample, peaks, known)
    for _ in range(6):
        r = r + dt * turned
        sample, peaks, known = observer.differences(np.stack([r, turned, np.zeros(3)]), last, dt)
        last = (sample, peaks, known)
    assert known == 1 + observer.HIGH and np.abs(sample[3:]).max() < 1e-9


def _rows(samples, states, width=observer.SAMPLE + 1):
    """Message rows holding ``states`` ((R, 3 + HIGH, 3)) and their samples' steps + 1."""
    rows = np.zeros((len(samples), width))
    rows[:, 3:observer.SAMPLE] = states.reshape(len(samples), -1)
    rows[:, observer.SAMPLE] = samples
    return rows


def test_an_arm_takes_the_freshest_sample_and_carries_it_over_its_age():
    dt, k = 0.02, 3 + observer.HIGH
    rng = np.random.default_rng(1)
    own = rng.normal(size=(4, k, 3))
    heard_states = rng.normal(size=(3, k, 3))
    # arm 0 informed; arm 1 hears row 0 (sample 7, age 2) and row 1 (sample 4); arm 2 hears row 1 only
    # (older than its own 6); arm 3 is outside the system
    heard = _rows(np.array([7, 4, 0]), heard_states)
    ages = np.array([2, 0, 0])
    index = np.array([[2, 2], [0, 1], [1, 2], [2, 2]])
    mask = np.array([[False, False], [True, True], [True, False], [False, False]])
    sample = np.array([9, 5, 6, 0])
    fallback = rng.normal(size=(4, 3, 3))
    measurement = rng.normal(size=(k, 3))
    delta = rng.normal(size=(4, 3))
    est, high, new = observer.relay(own[:, :3], own[:, 3:], sample, heard, index, ages, mask, dt, 10,
                                    np.array([True, False, False, False]), np.array([True, True, True, False]), delta,
                                    measurement, 100, fallback)
    got = np.concatenate([est, high], axis=1)
    np.testing.assert_array_equal(got[0], measurement)
    assert new[0] == 11
    np.testing.assert_allclose(got[1], observer.taylor(heard_states[0], np.array((2 + 1) * dt)))  # newer: taken
    assert new[1] == 7
    np.testing.assert_allclose(got[2], observer.taylor(own[2], np.array(dt)))  # its own is newer: kept, one period on
    assert new[2] == 6
    np.testing.assert_array_equal(got[3, 0], delta[3])  # outside: knows nothing
    assert new[3] == 0 and np.all(got[3, 1:] == 0)
    # a sample older than the horizon is not relayed: the averaging observer's estimate stands
    est, high, new = observer.relay(own[:, :3], own[:, 3:], sample, heard, index, ages, mask, dt, 10,
                                    np.array([True, False, False, False]), np.array([True, True, True, False]), delta,
                                    measurement, 3.5, fallback)  # arm 1's sample is 10 + 1 − 7 = 4 steps old, arm 2's 5
    np.testing.assert_array_equal(est[1:3], fallback[1:3])
    assert list(new) == [11, 0, 0, 0] and np.all(high[1:3] == 0)


def final_error(scenario, policy: str, steps: int, **channel) -> float:
    env = coop_marl.parallel_env(scenario, max_cycles=steps, channel=channel)
    pol = policies.make(policy, env)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
    return float(np.mean([i["tracking_error"] for i in infos.values()]))


def chord6(period: float):
    """6 iiwa on a ring with one chord, one informed arm, a circle of ``period`` [s] (the held-out
    issue's hand-written case)."""
    from coop_marl.task.scenario import load_scenario

    return load_scenario("ring4").with_overrides(
        name="chord6", num_arms=6, layout={"kind": "circle", "radius": 2.0},
        topology={"kind": "edges", "edges": [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [0, 3]]},
        reference={"kind": "circle", "radius": 0.1, "period": period, "height": 0.6})


def test_a_constant_delay_leaves_no_steady_lag():
    scenario = chord6(20.0)
    aware = final_error(scenario, "qp_aware", 1500, delay=8)
    blind = final_error(scenario, "qp_observer", 1500, delay=8)
    assert aware < 0.1e-3 < 1e-3 < blind  # measured 0.012 mm against qp_observer's several mm


def test_the_relay_s_columns_travel_only_where_messages_can_be_late():
    def load(policy, **channel):
        env = coop_marl.parallel_env("ring4", max_cycles=20, channel=channel)
        pol = policies.make(policy, env)
        obs, _ = env.reset(seed=0)
        while env.agents:
            obs, _, _, _, infos = env.step(pol(obs))
        return {i["bytes_sent"] / max(i["link_messages"], 1) for i in infos.values()}, env

    assert load("qp_aware")[0] == {MESSAGE_BYTES}
    assert load("qp_observer", delay=3)[0] == {MESSAGE_BYTES}
    by, env = load("qp_aware", delay=3, quantum=1e-3)
    assert by == {MESSAGE_BYTES + RELAY_BYTES}
    samples = env.unwrapped.system.snapshot.rows[:-1, observer.SAMPLE]
    assert np.all(samples == np.round(samples)) and samples.max() > 1  # the sample step is a stamp: not quantised


def test_relay_always_takes_the_relay_onto_the_ideal_channel_where_averaging_lags():
    from coop_marl.errors import PolicyError
    from coop_marl.task.scenario import load_scenario

    line = load_scenario("ring4").with_overrides(
        name="line8", num_arms=8, layout={"kind": "circle", "radius": 2.64}, topology={"kind": "line"},
        reference={"kind": "figure8", "radius": 0.1, "period": 15.0, "height": 0.6})

    def run(**kw):
        env = coop_marl.parallel_env(line, max_cycles=900)
        pol = policies.make("qp_aware", env, **kw)
        obs, _ = env.reset(seed=0)
        while env.agents:
            obs, _, _, _, infos = env.step(pol(obs))
        return float(np.mean([i["tracking_error"] for i in infos.values()])), infos["arm_1"]["bytes_sent"] / infos["arm_1"]["link_messages"]

    averaged, plain = run()
    relayed, relay_bytes = run(relay="always")
    assert plain == MESSAGE_BYTES and relay_bytes == MESSAGE_BYTES + RELAY_BYTES
    assert relayed < 0.1e-3 and averaged > 2e-3  # measured 0.019 mm against 15 mm at 1,500 steps
    with pytest.raises(PolicyError, match=r"relay = 'sometimes'; expected True .* 'always' or False"):
        policies.make("qp_aware", coop_marl.parallel_env("ring4"), relay="sometimes")
