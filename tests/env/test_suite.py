"""The benchmark suite, scheduled events, and the 100-arm system."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import coop_marl
from coop_marl import policies

ALL = coop_marl.list_scenarios()

#: the same kinds of event as faults8, early enough for a short test episode
FAST_EVENTS = [
    {"kind": "link_down", "step": 5, "edge": [2, 3]},
    {"kind": "noise", "step": 8, "sigma": 0.001},
    {"kind": "leave", "step": 10, "arm": 5},
    {"kind": "delay", "step": 12, "delay": 2},
    {"kind": "join", "step": 15, "arm": 7},
    {"kind": "informed", "step": 18, "informed": [4]},
    {"kind": "link_up", "step": 20, "edge": [2, 3]},
]


def test_the_suite_is_complete_and_tagged():
    for name in ("ring4", "line8", "star6", "grid9", "random12", "obstacles6", "panda4", "line100", "ring100", "mismatch4", "faults8"):
        assert name in ALL
    assert set(coop_marl.list_scenarios("benchmark")) == set(ALL)
    s = {n: coop_marl.load_scenario(n) for n in ALL}
    assert s["panda4"].robot == "panda" and s["mismatch4"].physics == "dynamic"
    assert len(s["star6"].informed) == 2 and s["random12"].topology.kind == "random"
    assert s["obstacles6"].obstacles and {o.motion for o in s["obstacles6"].obstacles} > {"static"}
    assert s["faults8"].events


@pytest.mark.parametrize("name", ALL)
def test_every_scenario_runs_fifty_qp_steps(name):
    env = coop_marl.parallel_env(name)
    policy = policies.make("qp", env)
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        views = {a: env.local_view(a) for a in env.agents}
        actions = policy(obs)
        for a, u in actions.items():  # each command solves its QP: equality met when optimal, box and rows always
            t, report = policy.controllers[a].stacked(views[a]), policy.last_reports[a]
            assert np.all(u >= t.box.lower - 1e-9) and np.all(u <= t.box.upper + 1e-9)
            assert np.all(t.inequality.G @ u <= t.inequality.h + 1e-7)
            if report.status == "optimal":
                np.testing.assert_allclose(t.equality.C @ u, t.equality.d, atol=1e-6)
        obs, _, _, _, infos = env.step(actions)
        assert all(np.isfinite(o).all() for o in obs.values())
        assert all(i["qp_status"] in (0, 1) for i in infos.values())  # optimal or elastic
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["line100", "ring100"])
def test_hundred_arms_links_and_api(name):
    env = coop_marl.parallel_env(name)
    assert env.topology.num_links == (99 if name == "line100" else 100)
    assert coop_marl.parallel_env(name, topology="complete").topology.num_links == 4950
    parallel_api_test(env, num_cycles=5)


def test_events_fire_in_info_and_follow_pettingzoo_conventions():
    env = coop_marl.parallel_env("faults8", events=FAST_EVENTS, max_cycles=25)
    policy = policies.make("qp", env)
    obs, infos = env.reset(seed=0)
    assert "arm_7" not in env.agents and "arm_7" not in obs  # absent until it joins
    seen = {}
    frozen = None
    for step in range(1, 26):
        obs, _, term, trunc, infos = env.step(policy(obs))
        for e in env.fired_events:
            seen.setdefault(e, step)
        if step == 10:
            assert term["arm_5"] and "arm_5" not in env.agents
            assert 5 not in env.current_neighbors(4) and 5 not in env.current_neighbors(6)
            frozen = env.world.q[5].copy()
        if step == 15:
            assert "arm_7" in env.agents and "arm_7" in obs
            assert set(env.current_neighbors(7)) == {0, 6}
    np.testing.assert_array_equal(env.world.q[5], frozen)
    assert seen == {
        "link [2, 3] drops": 5, "message noise σ = 0.001 m": 8, "arm_5 leaves": 10,
        "message delay = 2 steps": 12, "arm_7 joins": 15, "informed set becomes [4]": 18, "link [2, 3] returns": 20,
    }
    assert env.agents == []


def test_the_api_test_passes_with_events_firing():
    parallel_api_test(coop_marl.parallel_env("faults8", events=FAST_EVENTS, max_cycles=30), num_cycles=30)


def test_message_delay_and_noise():
    env = coop_marl.parallel_env("ring4", events=[{"kind": "delay", "step": 1, "delay": 3}])
    env.reset(seed=0)
    sent = []
    rng = np.random.default_rng(0)
    for _ in range(6):
        env.step({a: rng.uniform(-0.5, 0.5, 7) for a in env.agents})
        sent.append(env.system.snapshot.measured_delta.copy())
    view = env.local_view("arm_0")
    np.testing.assert_array_equal(view.neighbor_deltas["arm_1"], sent[-4][1])
    np.testing.assert_array_equal(view.delta, sent[-1][0])  # an arm knows its own δ now
    noisy = coop_marl.parallel_env("ring4", events=[{"kind": "noise", "step": 1, "sigma": 0.01}])
    noisy.reset(seed=0)
    noisy.step({a: np.zeros(7) for a in noisy.agents})
    snap = noisy.system.snapshot
    err = snap.received - snap.measured_delta
    assert 0.001 < np.abs(err).mean() < 0.03


@pytest.mark.parametrize(
    "events, message",
    [
        ([{"kind": "leave", "step": 5, "arm": 1}, {"kind": "leave", "step": 6, "arm": 3}], r"disconnects the remaining arms after step 6: groups \[\[2\], \[0\]\]|disconnects the remaining arms after step 6"),
        ([{"kind": "leave", "step": 5, "arm": 2}, {"kind": "join", "step": 9, "arm": 2}], "cannot come back once done"),
        ([{"kind": "link_down", "step": 5, "edge": [0, 2]}], r"\[0, 2\] is not a link"),
        ([{"kind": "leave", "step": 5, "arm": 0}], "no arm in the system receives the reference"),
        ([{"kind": "leave", "arm": 0}], "exactly one of step or time"),
        ([{"kind": "leave", "step": 3, "arm": 9}], "arm = 9 must be an arm index"),
    ],
)
def test_bad_schedules_are_refused_at_load_time(events, message):
    with pytest.raises(coop_marl.ScenarioError, match=message):
        coop_marl.load_scenario("ring4", events=events)


@pytest.mark.parametrize("name", ["qp", "qp_observer"])
def test_p6_faults8_reconverges_after_every_event(name):
    """Stated times: back below 1e-3 m within 8 s of the join, 6 s of any other event."""
    env = coop_marl.parallel_env("faults8")
    policy = policies.make(name, env)
    obs, _ = env.reset(seed=0)
    worst, fired, violations = [], [], 0
    d_safe = env.scenario.gains.d_safe
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        live = [a for a, on in zip(env.possible_agents, env.schedule.active) if on and a in infos]
        worst.append(max(infos[a]["tracking_error"] for a in live))
        if env.fired_events:
            fired.append((len(worst), env.fired_events[0]))
        violations += sum(i["joint_limit_violation"] + i["velocity_limit_violation"] + (i["min_obstacle_distance"] < d_safe) for i in infos.values())
    worst = np.array(worst)
    dt = env.scenario.dt
    assert len(fired) == len(env.scenario.events) and violations == 0
    for (step, what), nxt in zip(fired, [s for s, _ in fired[1:]] + [len(worst) + 1]):
        window = int((8.0 if "joins" in what else 6.0) / dt)
        after = worst[step - 1 : min(step - 1 + window, nxt - 1)]
        assert after.min() < 1e-3, what
        recovered = np.flatnonzero(after < 1e-3)[0]
        assert np.all(after[recovered:] < 1e-3), what
    assert worst[-1] < 1e-4


def test_supersuit_black_death_vectorises_arms_that_leave_and_join():
    ss = pytest.importorskip("supersuit")
    from coop_marl.learning.wrappers import black_death

    env = coop_marl.parallel_env("faults8", events=FAST_EVENTS, max_cycles=40)
    vec = ss.pettingzoo_env_to_vec_env_v1(black_death(env))
    vec = ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")
    obs = vec.reset()
    assert obs.shape == (8, env.obs_dim)
    rng = np.random.default_rng(0)
    dones_seen = 0
    for _ in range(90):  # crosses the leave, the join and two episode ends
        obs, rewards, dones, infos = vec.step(rng.uniform(-0.5, 0.5, (8, 7)).astype(np.float32))
        assert obs.shape == (8, env.obs_dim) and np.isfinite(obs).all()
        dones_seen += int(dones.all())
    assert dones_seen >= 2


def test_released_supersuit_black_death_never_ends_a_truncated_episode():
    """Why coop_marl.wrappers.black_death exists: remove this test once SuperSuit ships PR #265."""
    ss = pytest.importorskip("supersuit")
    env = ss.black_death_v3(coop_marl.parallel_env("ring4", max_cycles=3))
    env.reset(seed=0)
    for _ in range(3):
        _, _, term, trunc, _ = env.step({a: np.zeros(7) for a in env.possible_agents})
    if any(term.values()) or any(trunc.values()):
        pytest.skip("this SuperSuit release ends truncated episodes: the local fix can go")
    assert env.unwrapped.agents == [] and env.agents != []
