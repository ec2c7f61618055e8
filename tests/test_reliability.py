"""Reliability: the bad-input table, property tests, save/restore, processes and resources."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import coop_marl
from coop_marl import policies
from coop_marl.errors import ActionError, CoopMarlError, ScenarioError, TopologyError
from coop_marl.learning.wrappers import SafetyWrapper
from coop_marl.task.topology import build_graph

# --- the bad-input table: case → the error a user gets ---------------------------------------

SCENARIO_CASES = {
    "wrong type": ({"num_arms": 2.5}, "num_arms must be an integer; got 2.5"),
    "unknown key": ({"gains": {"kapa1": 1.0}}, r"unknown key 'kapa1' \(did you mean 'kappa1'\?\) in scenario.gains; valid keys are"),
    "negative gain": ({"gains": {"c0": -1.0}}, "gains.c0 = -1.0 must be > 0"),
    "c0·dt ≥ 1": ({"dt": 0.1, "gains": {"c0": 10.0}}, r"c0·dt = 10.0·0.1 = 1 must be < 1 .* lower c0 or dt"),
    "dt ≤ 0": ({"dt": 0.0}, r"dt = 0.0 must be > 0 \[s\]"),
    "unreachable reference": ({"reference": {"kind": "static", "center": [0.0, 0.0, 3.0]}}, "out of every arm's reach"),
    "obstacle on a base": ({"obstacles": [{"shape": "sphere", "size": [0.1], "position": [1.2, 0.0, 0.1]}], "layout": {"kind": "circle", "radius": 1.2}}, "overlaps the base of arm 0"),
    "arms on one spot": ({"num_arms": 2, "layout": {"kind": "explicit", "poses": [[0, 0, 0, 0], [0.1, 0, 0, 0]]}}, "arms 0 and 1 stand 0.100 m apart"),
    "duplicate informed id": ({"informed": [1, 1]}, r"informed set \[1, 1\] lists an arm twice"),
    "unknown robot": ({"robot": "ur5"}, r"robot = 'ur5' is unknown; expected one of \['iiwa', 'panda'\]"),
    "misspelt robot": ({"robot": "pand"}, r"robot = 'pand' is unknown \(did you mean 'panda'\?\); expected one of"),
    "bad literal": ({"physics": "dynamics"}, r"physics = 'dynamics' is not valid; expected one of"),
    "bad event": ({"events": [{"kind": "leave", "step": 3}]}, r"arm = None must be an arm index"),
    "epsilon too wide": ({"gains": {"epsilon": 2.2}}, "leaves no room"),
}


#: a table key its kind does not read: a warning naming it (the scenario still loads)
IDLE_KEY_CASES = {
    "edges on a ring": ({"topology": {"kind": "ring", "edges": [[0, 1]]}},
                        r"topology.edges = \[\[0, 1\]\] does nothing for topology.kind = 'ring' \(it is read by kind 'edges'\)"),
    "radius on a line": ({"layout": {"kind": "line", "radius": 2.0}}, r"layout.radius = 2.0 does nothing for layout.kind = 'line'"),
    "points on a circle": ({"reference": {"kind": "circle", "points": [[0, 0, 1]]}},
                           r"reference.points = .* is read by kind 'waypoints'"),
    "hub on a ring": ({"topology": {"kind": "ring", "hub": 2}}, r"topology.hub = 2 does nothing .* read by kind 'star'"),
    "period on waypoints": ({"reference": {"kind": "waypoints", "points": [[0.3, 0, 0.6], [0.4, 0, 0.6]], "period": 9.0}},
                            r"reference.period = 9.0 does nothing for reference.kind = 'waypoints' \(it is read by kind 'circle' or 'figure8'\)"),
}


@pytest.mark.parametrize("case", sorted(IDLE_KEY_CASES))
def test_a_key_the_kind_does_not_read_is_warned_of_once(case, monkeypatch):
    import warnings

    from coop_marl.errors import ScenarioWarning
    from coop_marl.task import scenario

    monkeypatch.setattr(scenario, "_WARNED", set())  # (another test may have warned of it in this process)
    data, message = IDLE_KEY_CASES[case]
    with pytest.warns(ScenarioWarning, match=message):
        s = coop_marl.Scenario.from_dict(data)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        s.with_overrides(max_cycles=7)  # validated again: not warned again


def test_an_event_after_the_episode_s_end_is_warned_of_once_and_one_within_it_is_not(monkeypatch):
    import warnings

    from coop_marl.errors import ScenarioWarning
    from coop_marl.task import scenario

    monkeypatch.setattr(scenario, "_WARNED", set())
    events = [{"kind": "noise", "step": 5, "sigma": 0.01}, {"kind": "noise", "time": 0.2, "sigma": 0.0}]  # 0.2 s: step 10
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        s = coop_marl.Scenario.from_dict({"max_cycles": 10, "events": events})  # the last step fires: no warning
    with pytest.warns(ScenarioWarning, match=r"1 of its 2 events come after the episode's last step \(max_cycles = 9\) and never "
                                             r"fire: events\[1\] \(noise\) at step 10; move them earlier or raise max_cycles"):
        s.with_overrides(max_cycles=9)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        s.with_overrides(max_cycles=9)  # once a process


def test_keys_the_kind_reads_and_defaults_left_in_give_no_warning():
    import warnings

    from coop_marl.errors import ScenarioWarning

    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        for name in coop_marl.list_scenarios():
            coop_marl.load_scenario(name)
        s = coop_marl.Scenario.from_dict({"topology": {"kind": "star", "hub": 2}, "layout": {"kind": "line", "spacing": 2.0}})
        coop_marl.Scenario.from_dict(s.to_dict())  # every default written out, as to_dict does


@pytest.mark.parametrize("case", sorted(SCENARIO_CASES))
def test_bad_scenario(case):
    data, message = SCENARIO_CASES[case]
    with pytest.raises(ScenarioError, match=message):
        coop_marl.Scenario.from_dict(data)


def test_malformed_toml(tmp_path):
    f = tmp_path / "x.toml"
    f.write_text("[gains\nc0 = 1")
    with pytest.raises(ScenarioError, match=r"is not valid TOML"):
        coop_marl.load_scenario(f)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"c0": "fast"}, "gains.c0 must be a number; got 'fast'"),
        ({"num_arms": 0}, "num_arms = 0 must be at least 1"),
        ({"topology": "mesh"}, r"topology.kind = 'mesh' is not valid"),
        ({"colour": "red"}, r"unknown override 'colour'; valid keys are"),
        ({"num_arm": 3}, r"unknown override 'num_arm' \(did you mean 'num_arms'\?\); valid keys are"),
        ({"scenari": "star6"}, r"unknown override 'scenari' \(did you mean the argument 'scenario'\?\)"),
        ({"render_mod": "rgb_array"}, r"'render_mod' \(did you mean the argument 'render_mode'\?\)"),
        ({"render_mode": "video"}, r"render_mode = 'video' is not supported"),
    ],
)
def test_bad_overrides(kwargs, message):
    with pytest.raises(ScenarioError, match=message):
        coop_marl.parallel_env("ring4", **kwargs)


@pytest.mark.parametrize(
    "kind, kw, message",
    [
        ("edges", {"edges": [[0, 1], [2, 3]]}, r"arms \[2, 3\] are unreachable from arm 0"),
        ("edges", {"edges": [[0, 4]]}, "names arm 4, which does not exist"),
        ("edges", {"edges": [[2, 2]]}, "self-loop"),
        ("grid", {"rows": 3}, "cannot fill 3 rows evenly"),
        ("random", {"p": 0.0}, r"edge probability p=0.0 must be in \(0, 1\]"),
        ("rng", {}, r"unknown topology 'rng' \(did you mean 'ring'\?\); expected one of"),
    ],
)
def test_bad_topologies(kind, kw, message):
    with pytest.raises(TopologyError, match=message):
        build_graph(kind, 4, **kw)


ACTION_CASES = {
    "unknown agent": (lambda acts: {**acts, "arm_7": np.zeros(7)}, r"actions for unknown agents \['arm_7'\]"),
    "missing agent": (lambda acts: {k: v for k, v in acts.items() if k != "arm_2"}, r"no action for live agents \['arm_2'\]"),
    "wrong shape": (lambda acts: {**acts, "arm_1": np.zeros((7, 1))}, r"action of arm_1 has shape \(7, 1\); expected \(7,\)"),
    "wrong dtype": (lambda acts: {**acts, "arm_1": np.full(7, 1 + 1j)}, "action of arm_1 is not a real number array"),
    "strings": (lambda acts: {**acts, "arm_1": ["a"] * 7}, "action of arm_1 is not a real number array"),
    "NaN": (lambda acts: {**acts, "arm_3": np.array([0, 0, np.nan, 0, 0, 0, 0])}, "action of arm_3 is not finite"),
    "inf": (lambda acts: {**acts, "arm_0": np.full(7, np.inf)}, "action of arm_0 is not finite"),
    "not a dict": (lambda acts: list(acts.values()), "actions must be a dict"),
}


@pytest.mark.parametrize("case", sorted(ACTION_CASES))
def test_bad_actions_leave_the_env_usable(case):
    make, message = ACTION_CASES[case]
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    zeros = {a: np.zeros(7) for a in env.agents}
    before = (env.world.q.copy(), env.system.steps, env.state().copy())
    with pytest.raises(ActionError, match=message):
        env.step(make(zeros))
    assert np.array_equal(env.world.q, before[0]) and env.system.steps == before[1] and np.array_equal(env.state(), before[2])
    env.step(zeros)
    assert env.system.steps == 1


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda env: policies.make("ppo2", env), r"unknown policy 'ppo2' \(did you mean 'ppo'\?\); registered policies are"),
        (lambda env: policies.make("qp", env, solver="gurobi"), "QP solver 'gurobi' is not available; installed backends are"),
        (lambda env: SafetyWrapper(env, solver="gurobi"), "QP solver 'gurobi' is not available; installed backends are"),
        (lambda env: policies.make("residual_ppo", env, path="/nonexistent/run"), "checkpoint '/nonexistent/run' does not exist"),
        (lambda env: env.local_view("arm_9"), r"unknown agent 'arm_9'"),
        (lambda env: env.restore_state(3), "takes a token from save_state"),
    ],
)
def test_bad_policy_names_paths_and_calls(call, message):
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    with pytest.raises(CoopMarlError, match=message):
        call(env)


# --- property tests ----------------------------------------------------------------------------

PROPERTY_SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)


@st.composite
def scenarios(draw, moving=True):
    n = draw(st.integers(1, 12))
    robot = draw(st.sampled_from(["iiwa", "panda"]))
    kind = draw(st.sampled_from(["ring", "line", "star", "complete", "random"]))
    informed = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=min(n, 3), unique=True))
    radius = max(1.2, 0.3 * n)
    obstacles = []
    for _ in range(draw(st.integers(0, 2))):
        angle = draw(st.floats(0, 2 * np.pi))
        r = draw(st.floats(0.0, radius - 0.7))
        ob = {"shape": draw(st.sampled_from(["sphere", "box"])), "position": [r * np.cos(angle), r * np.sin(angle), draw(st.floats(0.9, 1.3))]}
        ob["size"] = [0.06] if ob["shape"] == "sphere" else [0.05, 0.05, 0.05]
        if moving and draw(st.booleans()):
            ob.update(motion="circle", radius=0.2, period=draw(st.floats(8.0, 20.0)))
        obstacles.append(ob)
    topology = {"kind": kind, "seed": draw(st.integers(0, 5))} if kind == "random" else {"kind": kind}  # (seed: random's)
    return dict(num_arms=n, robot=robot, topology=topology, informed=sorted(informed),
                layout={"kind": "circle", "radius": radius}, obstacles=obstacles, physics=draw(st.sampled_from(["kinematic", "dynamic"])),
                reference=draw(st.sampled_from(["static", "circle", "figure8"])), max_cycles=25)


def _check_step(env, obs, infos):
    keys = {"tracking_error", "manipulability", "min_obstacle_distance", "joint_limit_violation", "velocity_limit_violation", "collision", "cost"}
    for a in env.agents:
        assert np.all(np.isfinite(obs[a])) and env.observation_space(a).contains(obs[a])
        assert keys <= set(infos[a])


@pytest.mark.slow
@PROPERTY_SETTINGS
@given(kw=scenarios(), seed=st.integers(0, 2**16), data=st.data())
def test_random_scenarios_and_actions_never_break(kw, seed, data):
    env = coop_marl.parallel_env("ring4", **kw)
    obs, infos = env.reset(seed=seed)
    _check_step(env, obs, infos)
    scale = data.draw(st.sampled_from([0.1, 1.0, 3.0]))  # 3.0: beyond the limits, clipped and reported
    rng = np.random.default_rng(seed)
    vmax, lo, hi = env.robot.velocity_array, env.robot.lower_array, env.robot.upper_array
    while env.agents:
        actions = {a: scale * rng.uniform(-1, 1, 7) * vmax for a in env.agents}
        obs, rewards, term, trunc, infos = env.step(actions)
        _check_step(env, obs, infos)
        assert all(np.isfinite(r) for r in rewards.values())
        snap = env.system.snapshot
        for a in env.agents if env.agents else infos:
            i = env.agent_index[a]
            # the flag is exactly "some joint was asked beyond its limit"
            assert infos[a]["velocity_limit_violation"] == bool(np.any(np.abs(actions[a]) > vmax + 1e-9))
            err = np.linalg.norm(snap.true.ee[i] - env.offsets[i] - env.reference(env.system.t)[0])
            assert infos[a]["tracking_error"] == pytest.approx(err, abs=1e-12)
            if env.scenario.physics == "kinematic":  # joints stop at their limits
                assert np.all(env.world.q[i] >= lo - 1e-9) and np.all(env.world.q[i] <= hi + 1e-9)
    env.close()


@pytest.mark.slow
@PROPERTY_SETTINGS
@given(kw=scenarios(moving=False), seed=st.integers(0, 2**16))
def test_qp_policy_keeps_limits_and_distance_on_random_scenarios(kw, seed):
    env = coop_marl.parallel_env("ring4", **kw)
    policy = policies.make("qp", env)
    obs, _ = env.reset(seed=seed)
    d_safe = env.scenario.gains.d_safe
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        _check_step(env, obs, infos)
        for i in infos.values():
            assert not i["joint_limit_violation"] and not i["velocity_limit_violation"]
            assert i["min_obstacle_distance"] >= d_safe - 1e-3
            assert i["qp_status"] in (0, 1)  # optimal or elastic
    env.close()


# --- save / restore -----------------------------------------------------------------------------


@pytest.mark.parametrize("name, physics", [("faults8", "kinematic"), ("mismatch4", "dynamic"), ("obstacles6", "kinematic")])
def test_restored_episode_is_identical_bit_for_bit(name, physics):
    env = coop_marl.parallel_env(name, physics=physics, events=[
        {"kind": "noise", "step": 5, "sigma": 0.001}, {"kind": "delay", "step": 8, "delay": 2},
    ] if name == "faults8" else ())
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-0.5, 0.5, 7) for a in env.possible_agents} for _ in range(60)]
    for k in range(20):
        env.step({a: acts[k][a] for a in env.agents})
    token = env.save_state()

    def continue_():
        out = []
        for k in range(20, 60):
            obs, rew, term, trunc, infos = env.step({a: acts[k][a] for a in env.agents})
            out.append((obs, rew, term, trunc, {a: {x: y for x, y in i.items()} for a, i in infos.items()}, env.state().copy()))
        return out

    first = continue_()
    env.restore_state(token)
    second = continue_()
    for a, b in zip(first, second):
        assert a[1:4] == b[1:4] and a[4] == b[4]
        assert all(np.array_equal(a[0][k], b[0][k]) for k in a[0])
        assert np.array_equal(a[5], b[5])


# --- processes and resources ---------------------------------------------------------------------


def test_envs_pickle_and_rebuild():
    env = coop_marl.parallel_env("star6", c0=4.0)
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.scenario == env.scenario and clone.world.client_id != env.world.client_id
    a, _ = env.reset(seed=9)
    b, _ = clone.reset(seed=9)
    assert all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_supersuit_worker_processes():
    ss = pytest.importorskip("supersuit")
    vec = ss.pettingzoo_env_to_vec_env_v1(coop_marl.parallel_env("ring4", max_cycles=20))
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=2, base_class="stable_baselines3")
    obs = vec.reset()
    assert obs.shape[0] == 8
    for _ in range(25):
        obs, rew, done, info = vec.step(np.zeros((8, 7), np.float32))
        assert np.isfinite(obs).all()
    vec.close()


@pytest.mark.slow
def test_sb3_subproc_vec_env():
    pytest.importorskip("stable_baselines3")
    import gymnasium
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id" makes a worker process import coop_marl (and so register the id) first
    vec = SubprocVecEnv([lambda: gymnasium.make("coop_marl:coop_marl/CoopArms-v0", max_cycles=10)] * 2)
    obs = vec.reset()
    for _ in range(12):
        obs, rew, done, info = vec.step(np.zeros((2, 28), np.float32))
    assert obs.shape == (2, 4 * coop_marl.parallel_env().obs_dim) and np.isfinite(obs).all()
    vec.close()


@pytest.mark.slow
def test_reset_close_cycles_free_clients_and_memory():
    import gc

    from coop_marl.benchmark.bench import _rss_mb

    gc.collect()  # (clients of earlier tests' envs that are garbage now are freed first)
    ids, rss = [], []
    for k in range(60):
        env = coop_marl.parallel_env("ring4")
        env.reset(seed=k)
        ids.append(env.world.client_id)
        env.close()
        env.close()  # idempotent
        if k in (10, 59):
            rss.append(_rss_mb())
    # the same client slot comes back: none leaked (a leak takes a new slot every cycle; the slots other live envs of the
    # process hold are below the first)
    assert max(ids) <= ids[0], ids
    assert rss[1] - rss[0] < 20.0, rss  # bounded (measured: flat; see scripts/soak.py)


def test_short_soak():
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "soak.py"
    spec = importlib.util.spec_from_file_location("soak", path)
    soak = importlib.util.module_from_spec(spec)
    sys.modules["soak"] = soak
    spec.loader.exec_module(soak)
    for policy in ("qp", "random"):
        report = soak.soak("faults8", policy, agent_steps=8000, seed=1)
        assert report["nan"] == 0 and report["agent_steps"] >= 8000
        if policy == "qp":
            assert report["violations"] == 0 and report["failed"] == 0
