"""The ParallelEnv against PettingZoo's and Gymnasium's checkers, locality, rollouts."""

from __future__ import annotations

import itertools
import re

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import coop_marl
from coop_marl.errors import ActionError

CYCLES = 30
SCENARIOS = coop_marl.list_scenarios()
SMALL_SCENARIOS = [s for s in SCENARIOS if coop_marl.load_scenario(s).num_arms <= 16]
GRID = list(itertools.product(["iiwa", "panda"], ["ring", "star", "complete", "random"], ["kinematic", "dynamic"]))


def _grid_kwargs(robot, topology, physics):
    return dict(robot=robot, topology=topology, physics=physics, num_arms=5, informed=[0, 2])


@pytest.mark.parametrize("name", SMALL_SCENARIOS)
def test_bundled_scenarios_pass_the_pettingzoo_checks(name):
    env = coop_marl.parallel_env(name)
    env.reset(seed=0)
    if set(env.agents) == set(env.possible_agents):
        parallel_api_test(env, num_cycles=CYCLES)
    else:  # an arm absent from the start (faults8's arm_7, joining at 22 s) is not done when the checker's
        # 30-step cap ends the episode, and PettingZoo's checker notes it
        with pytest.warns(UserWarning, match="No agents present but not all possible_agents are terminated or truncated"):
            parallel_api_test(env, num_cycles=CYCLES)
    parallel_seed_test(lambda: coop_marl.parallel_env(name), num_cycles=CYCLES)


@pytest.mark.parametrize("robot, topology, physics", GRID)
def test_grid_passes_the_pettingzoo_checks(robot, topology, physics):
    kw = _grid_kwargs(robot, topology, physics)
    parallel_api_test(coop_marl.parallel_env(**kw), num_cycles=CYCLES)
    parallel_seed_test(lambda: coop_marl.parallel_env(**kw), num_cycles=CYCLES)


@pytest.mark.parametrize("name", SMALL_SCENARIOS)
def test_rgb_array_frames(name):
    env = coop_marl.parallel_env(name, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    s = env.scenario.camera
    assert frame.shape == (s.height, s.width, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # not a blank image
    env.close()


@pytest.mark.parametrize("robot, physics", [("iiwa", "kinematic"), ("panda", "dynamic")])
def test_rgb_array_frames_on_the_grid(robot, physics):
    env = coop_marl.parallel_env(render_mode="rgb_array", robot=robot, physics=physics, camera={"width": 96, "height": 64})
    env.reset(seed=1)
    env.step({a: np.zeros(7) for a in env.agents})
    assert env.render().shape == (64, 96, 3)
    env.close()


def test_aec_form_passes_api_test():
    api_test(coop_marl.env(), num_cycles=CYCLES)


def test_centralised_gymnasium_env_passes_check_env():
    env = gymnasium.make("coop_marl/CoopArms-v0", max_cycles=50)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    env.close()


def test_centralised_env_maps_the_flat_action_to_the_arms_and_averages_the_rewards():
    central = coop_marl.CentralizedEnv("ring4", max_cycles=5)
    twin = coop_marl.parallel_env("ring4", max_cycles=5)
    flat, _ = central.reset(seed=3)
    obs, _ = twin.reset(seed=3)
    np.testing.assert_array_equal(flat, np.concatenate([obs[a] for a in twin.possible_agents]))
    m, n = twin.robot.dof, twin.num_agents
    action = np.random.default_rng(0).uniform(-0.3, 0.3, n * m)
    flat, reward, done, trunc, info = central.step(action)
    obs, rewards, *_ = twin.step({a: action[k * m:(k + 1) * m] for k, a in enumerate(twin.possible_agents)})
    np.testing.assert_array_equal(flat, np.concatenate([obs[a] for a in twin.possible_agents]))
    assert reward == pytest.approx(np.mean(list(rewards.values())), rel=1e-12)
    assert not done and not trunc and set(info["agents"]) == set(twin.possible_agents)
    for bad in (action[:-1], np.append(action, 0.0), action.reshape(n, m)):
        with pytest.raises(ActionError, match=rf"action has shape \({bad.shape[0]},"):
            central.step(bad)
    ends = [central.step(np.zeros(n * m))[2:4] for _ in range(4)]  # max_cycles = 5: truncated at the fifth step
    assert ends == [(False, False)] * 3 + [(False, True)]
    central.close(), twin.close()


def test_spaces_layout_and_infos():
    env = coop_marl.parallel_env()
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == ["arm_0", "arm_1", "arm_2", "arm_3"]
    assert env.observation_space("arm_1") is env.observation_space("arm_1")
    box = env.action_space("arm_0")
    np.testing.assert_allclose(box.high, env.robot.velocity_array.astype(np.float32))
    layout = env.unwrapped.obs_layout
    o = obs["arm_0"]
    assert o.dtype == np.float32 and o.shape == (env.obs_dim,)
    assert sum(sl.stop - sl.start for sl in layout.values()) == env.obs_dim
    view = env.unwrapped.local_view("arm_0")
    np.testing.assert_allclose(o[layout["q"]], view.q, rtol=1e-6)
    assert o[layout["rho"]][0] == 1 and obs["arm_1"][layout["rho"]][0] == 0
    np.testing.assert_allclose(o[layout["reference_error"]], view.reference - view.delta, atol=1e-6)
    assert np.all(obs["arm_2"][layout["reference_error"]] == 0)
    # consensus error = eq. (1) / c0 computed from the local view alone
    own = view.delta
    others = list(view.neighbor_deltas.values())
    target = (own + sum(others) + view.reference) / (1 + len(others) + 1)
    np.testing.assert_allclose(o[layout["consensus_error"]], target - own, atol=1e-6)
    for key in ("tracking_error", "manipulability", "min_obstacle_distance", "joint_limit_violation", "velocity_limit_violation", "collision"):
        assert key in infos["arm_0"]
    assert infos["arm_0"]["tracking_error"] == pytest.approx(np.linalg.norm(view.delta - view.reference), abs=1e-9)
    assert env.state().shape == env.state_space.shape
    env.close()


def test_local_view_holds_only_neighbours():
    env = coop_marl.parallel_env(num_arms=6, topology="line", informed=[5])
    env.reset(seed=0)
    view = env.local_view("arm_0")
    assert set(view.neighbor_deltas) == {"arm_1"}
    assert view.reference is None and view.reference_velocity is None and view.rho == 0
    assert env.local_view("arm_5").reference is not None
    assert env.topology.num_links == 5 and env.topology.neighbors(2) == (1, 3)
    env.close()


def test_local_views_are_read_only_and_a_step_leaves_the_last_ones_unchanged():
    env = coop_marl.parallel_env("ring4")
    env.reset(seed=0)
    env.step({a: np.full(7, 0.1) for a in env.agents})
    view = env.local_view("arm_1")
    kept = {k: np.array(getattr(view, k)) for k in ("q", "dq", "delta", "jacobian", "reference_estimate")}
    nbr = {a: d.copy() for a, d in view.neighbor_deltas.items()}
    for name in kept:
        with pytest.raises(ValueError, match="read-only"):
            getattr(view, name)[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        next(iter(view.neighbor_deltas.values()))[0] = 1.0
    env.step({a: np.full(7, -0.2) for a in env.agents})
    for name, before in kept.items():  # the old view still holds its step's numbers
        np.testing.assert_array_equal(getattr(view, name), before)
    for a, d in view.neighbor_deltas.items():
        np.testing.assert_array_equal(d, nbr[a])
    assert not np.array_equal(env.local_view("arm_1").q, kept["q"])
    env.close()


def _rollout(env, steps, perturb=None, seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    history = [obs["arm_0"].copy()]
    for t in range(steps):
        actions = {a: rng.uniform(-0.5, 0.5, 7) for a in env.agents}
        if perturb:
            actions[perturb] = np.full(7, 0.8 if t % 2 else -0.8)
        obs, *_ = env.step(actions)
        history.append(obs["arm_0"].copy())
    return np.array(history)


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_locality_non_neighbour_actions_do_not_reach_arm_0(physics):
    """On a line 0-1-2-3-4-5, arm_3 is not a neighbour of arm_0; arm_1 is."""
    make = lambda: coop_marl.parallel_env(num_arms=6, topology="line", layout={"kind": "line", "spacing": 2.0}, physics=physics)
    base = _rollout(make(), 20)
    far = _rollout(make(), 20, perturb="arm_3")
    near = _rollout(make(), 20, perturb="arm_1")
    np.testing.assert_array_equal(base, far)
    assert np.abs(base - near).max() > 1e-3


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_thousand_random_steps(physics):
    env = coop_marl.parallel_env(physics=physics, max_cycles=1000)
    obs, _ = env.reset(seed=3)
    steps = 0
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, term, trunc, infos = env.step(actions)
        steps += 1
        assert all(np.isfinite(o).all() for o in obs.values())
        assert all(np.isfinite(r) for r in rewards.values())
    assert steps == 1000 and env.agents == []
    env.close()


def test_team_reward_is_the_mean():
    env = coop_marl.parallel_env(reward={"mode": "team"})
    env.reset(seed=0)
    _, rewards, *_ = env.step({a: np.full(7, 0.1) for a in env.agents})
    assert len(set(rewards.values())) == 1
    ind = coop_marl.parallel_env()
    ind.reset(seed=0)
    _, r2, *_ = ind.step({a: np.full(7, 0.1) for a in ind.agents})
    assert list(rewards.values())[0] == pytest.approx(np.mean(list(r2.values())))


def test_out_of_range_actions_are_clipped_and_reported():
    env = coop_marl.parallel_env()
    env.reset(seed=0)
    q0 = env.world.q.copy()
    acts = {a: np.zeros(7) for a in env.agents}
    acts["arm_2"] = np.full(7, 100.0)
    _, _, _, _, infos = env.step(acts)
    assert infos["arm_2"]["velocity_limit_violation"] and not infos["arm_1"]["velocity_limit_violation"]
    np.testing.assert_allclose(env.world.q[2], q0[2] + env.robot.velocity_array * env.scenario.dt)


def test_kinematic_joint_limit_is_an_end_stop():
    env = coop_marl.parallel_env()
    env.reset(seed=0)
    acts = {a: np.zeros(7) for a in env.agents}
    acts["arm_0"] = env.robot.velocity_array.copy()
    seen = False
    for _ in range(150):
        _, _, _, _, infos = env.step(acts)
        seen |= infos["arm_0"]["joint_limit_violation"]
    assert seen
    assert np.all(env.world.q[0] <= env.robot.upper_array + 1e-12)


@pytest.mark.parametrize(
    "actions, message",
    [
        ({"arm_9": np.zeros(7)}, "unknown agents"),
        ({"arm_0": np.zeros(7)}, "no action for live agents"),
        ("zeros", "must be a dict"),
    ],
)
def test_bad_action_dicts(actions, message):
    env = coop_marl.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ActionError, match=message):
        env.step(actions)


class _Unconvertible:
    """An action numpy cannot turn into an array (its __array__ raises TypeError)."""

    def __array__(self, *args, **kwargs):
        raise TypeError("not an array")


@pytest.mark.parametrize("bad, message", [(np.zeros(6), r"shape \(6,\)"), (np.full(7, np.nan), "not finite"), ("x", "not a real number array"),
                                          (_Unconvertible(), "not a real number array")])
def test_bad_actions_name_the_agent_and_leave_the_world_unchanged(bad, message):
    env = coop_marl.parallel_env()
    env.reset(seed=0)
    q = env.world.q.copy()
    acts = {a: np.zeros(7) for a in env.agents}
    acts["arm_3"] = bad
    with pytest.raises(ActionError, match=f"arm_3.*{message}|{message}.*arm_3|action of arm_3"):
        env.step(acts)
    np.testing.assert_array_equal(env.world.q, q)
    env.step({a: np.zeros(7) for a in env.agents})  # still usable


def test_reset_seed_determines_the_initial_state():
    a, b = coop_marl.parallel_env(), coop_marl.parallel_env()
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    oc, _ = b.reset(seed=12)
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    assert not np.array_equal(oa["arm_0"], oc["arm_0"])


def test_a_seed_numpy_cannot_take_is_refused_by_name_and_numpy_integers_are_taken():
    env = coop_marl.parallel_env(max_cycles=3)
    ref, _ = env.reset(seed=7)
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(coop_marl.SeedError, match=rf"reset: seed = {re.escape(repr(bad))}; expected None or a whole number >= 0"):
            env.reset(seed=bad)
    got, _ = env.reset(seed=np.int64(7))
    assert all(np.array_equal(ref[k], got[k]) for k in ref)
    flat = coop_marl.CentralizedEnv("ring4", max_cycles=3)
    with pytest.raises(coop_marl.SeedError, match=r"seed = -2"):
        flat.reset(seed=-2)
    assert flat.reset(seed=np.uint8(7))[0].shape == flat.observation_space.shape


def test_a_scenario_that_is_neither_name_path_nor_scenario_is_refused_by_type():
    env = coop_marl.parallel_env(max_cycles=3)
    with pytest.raises(coop_marl.ScenarioError, match=r"\(a CoopArmsEnv\); expected a bundled scenario's name.*pass env.scenario"):
        coop_marl.CentralizedEnv(env)
    with pytest.raises(coop_marl.ScenarioError, match=r"scenario = 3 \(a int\); expected"):
        coop_marl.parallel_env(3)
    assert coop_marl.CentralizedEnv(env.scenario, max_cycles=3).par.scenario.name == env.scenario.name


def test_terminate_on_collision():
    env = coop_marl.parallel_env(num_arms=2, layout={"kind": "line", "spacing": 0.5}, terminate_on_collision=True, init={"q_noise": 0.0})
    _, infos = env.reset(seed=0)
    assert not infos["arm_0"]["collision"]
    turn = np.zeros(7)
    turn[0] = -env.robot.velocity_array[0]  # arm_0 swings towards arm_1
    for _ in range(100):
        _, _, term, _, infos = env.step({a: turn if a == "arm_0" else np.zeros(7) for a in env.agents})
        if any(term.values()):
            break
    assert infos["arm_0"]["collision"] and term["arm_0"]
    assert "arm_0" not in env.agents


def test_initial_configuration_overlapping_an_obstacle_is_refused():
    from coop_marl.sim.robots import get_robot

    tool = get_robot("iiwa").home_tool_position
    env = coop_marl.parallel_env(num_arms=1, layout={"kind": "explicit", "poses": [[0, 0, 0, 0]]}, init={"q_noise": 0.0},
                                 obstacles=[{"shape": "sphere", "size": [0.2], "position": tool.tolist()}])
    with pytest.raises(coop_marl.ScenarioError, match="arm_0 starts .* from obstacle_0"):
        env.reset(seed=0)


@pytest.mark.parametrize("name", ["ring4", "faults8", "obstacles6"])
def test_compiled_observations_equal_the_numpy_reference(name):
    from coop_marl.sim import kernels as _kernels
    from coop_marl.views import observation

    if not _kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    env = coop_marl.parallel_env(name, events=[{"kind": "delay", "step": 2, "delay": 2}, {"kind": "noise", "step": 3, "sigma": 0.01}])
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(8):
        env.step({a: rng.uniform(-0.5, 0.5, 7) for a in env.agents})
        fast = env.system.observations()
        ref = env.system.obs_template.copy()
        observation.assemble_numpy(ref, env.obs_layout, env.system.snapshot, env.comm, env.system.lower, env.system.upper)
        observation.fill_estimates_numpy(ref, env.obs_layout, env.system.snapshot, env.comm)
        if len(env.system.snapshot.proximity):
            d, direction = observation.nearest_obstacle(env.system.snapshot, env.scenario.gains.d_influence)
            ref[:, env.obs_layout["obstacle_distance"]] = d[:, None]
            ref[:, env.obs_layout["obstacle_direction"]] = direction
        np.testing.assert_allclose(fast, ref, rtol=1e-6, atol=1e-7)


def test_gymnasium_check_env_passes_headless_and_human_mode_says_why_not(monkeypatch):
    """The checker tries every offered render mode; "human" without a display would exit the process."""
    import subprocess
    import sys

    code = ("import gymnasium; from gymnasium.utils.env_checker import check_env; "
            "env = gymnasium.make('coop_marl:coop_marl/CoopArms-v0'); check_env(env.unwrapped); print('passed')")
    env_vars = {k: v for k, v in __import__("os").environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env_vars)
    assert proc.returncode == 0 and "passed" in proc.stdout, proc.stderr[-2000:]
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(coop_marl.WorldError, match="no display .* use render_mode='rgb_array'"):
        coop_marl.parallel_env("ring4", render_mode="human")


def test_all_arms_keeps_every_arm_with_the_same_info_keys_and_passes_the_api_test():
    from coop_marl.learning.wrappers import AllArms

    events = [{"kind": "leave", "step": 3, "arm": 5}, {"kind": "join", "step": 6, "arm": 7}]
    parallel_api_test(AllArms(coop_marl.parallel_env("faults8", max_cycles=12, events=events), terminate_departed=False),
                      num_cycles=12)
    for departed_done in (True, False):
        env = AllArms(coop_marl.parallel_env("faults8", max_cycles=8, events=events), terminate_departed=departed_done)
        obs, infos = env.reset(seed=0)
        keys = set(infos["arm_0"])
        assert list(obs) == env.possible_agents and all(set(i) == keys for i in infos.values())
        assert infos["arm_7"]["active"] == 0.0 and np.all(obs["arm_7"] == 0) and np.isnan(infos["arm_7"]["tracking_error"])
        for step in range(1, 9):
            obs, rew, term, trunc, infos = env.step({a: np.zeros(7) for a in env.possible_agents})
            assert list(obs) == env.possible_agents and all(set(i) == keys for i in infos.values())
            assert infos["arm_5"]["active"] == float(step <= 3) and infos["arm_7"]["active"] == float(step >= 6)
            assert (rew["arm_5"] == 0.0) == (step > 3) and (infos["arm_5"]["tracking_error"] > 0) == (step <= 3)
            assert np.isnan(infos["arm_5"]["tracking_error"]) == (step > 3)
            assert step <= 3 or np.isnan(infos["arm_5"]["min_obstacle_distance"])  # gone: NaN, as its every real number
            assert all(np.isfinite(i["min_obstacle_distance"]) for i in infos.values() if i["active"])  # present: finite
            assert term["arm_5"] is (departed_done and step >= 3)  # done from its leave on, if asked
            assert not any(term[a] for a in term if a != "arm_5") and all(t == (step == 8 and not term[a]) for a, t in trunc.items())
        assert env.agents == []


def test_observations_have_six_neighbour_slots_unless_the_graph_needs_more():
    # 7 joints: q, dq, both limit margins (4 × 7), μ, consensus, reference error and velocity
    # (1 + 3 × 3), estimate error and velocity (6), ρ (1), nearest obstacle (4), and per slot
    # δ_j − δ_i, r̂_j − r̂_i, v̂_j − v̂_i and the mask (10)
    for name, slots in (("ring4", 6), ("star6", 6), ("grid9", 6)):
        env = coop_marl.parallel_env(name)
        assert env.num_slots == slots and env.obs_dim == 28 + 10 + 6 + 1 + 4 + 10 * slots == 109, name
    dense = coop_marl.parallel_env(num_arms=9, topology="complete")  # degree 8: wider, by as much as it needs
    assert dense.num_slots == 8 and dense.obs_dim == 49 + 10 * 8
    with pytest.raises(coop_marl.ScenarioError, match="neighbor_slots"):
        coop_marl.parallel_env(num_arms=9, topology="complete", neighbor_slots=6)


def _same_step(dicts, rows, env):
    """``step()``'s dicts and ``step_rows()``'s arrays of one step say the same."""
    obs, rew, term, trunc, infos = dicts
    assert list(obs) == rows.agents == [env.possible_agents[i] for i in rows.arms]
    for a, i in zip(rows.agents, rows.arms.tolist()):
        assert np.array_equal(obs[a], rows.observations[i])
        assert rew[a] == rows.rewards[i] and term[a] == rows.terminated[i] and trunc[a] == rows.truncated
        assert infos[a] == rows.infos[a]


@pytest.mark.parametrize("overrides", [
    {"events": [{"kind": "leave", "step": 3, "arm": 5}, {"kind": "join", "step": 6, "arm": 7}], "max_cycles": 9},
    {"num_arms": 2, "layout": {"kind": "line", "spacing": 0.5}, "terminate_on_collision": True, "init": {"q_noise": 0.0},
     "max_cycles": 60},
])
def test_step_rows_is_step_as_arrays_through_leaves_joins_collisions_and_the_time_limit(overrides):
    name = "faults8" if "events" in overrides else "ring4"
    by_dict, by_rows = coop_marl.parallel_env(name, **overrides), coop_marl.parallel_env(name, **overrides)
    by_dict.reset(seed=3)
    by_rows.reset(seed=3)
    rng, seen = np.random.default_rng(0), set()
    while by_dict.agents:
        u = rng.uniform(-1.5, 1.5, (len(by_dict.agents), 7))  # past the velocity box: clipped and reported
        if name == "ring4":
            u[0, 0] = -by_dict.robot.velocity_array[0]  # arm_0 swings into arm_1
        before = list(by_dict.agents)
        by_dict.annotate(before[0], {"mark": 1.0})
        by_rows.annotate(before[0], {"mark": 1.0})
        dicts = by_dict.step(dict(zip(before, u)))
        rows = by_rows.step_rows(u)
        _same_step(dicts, rows, by_dict)
        assert by_rows.agents == by_dict.agents and rows.infos[before[0]]["mark"] == 1.0
        seen |= {"left" for t in dicts[2].values() if t} | ({"joined"} if len(dicts[0]) > len(before) else set())
        seen |= {"clipped"} if any(i["velocity_limit_violation"] for i in dicts[4].values()) else set()
    assert seen >= ({"left", "joined", "clipped"} if name == "faults8" else {"left", "clipped"})


@pytest.mark.parametrize("bad, message", [(np.zeros((4, 6)), r"shape \(4, 6\); expected \(4, 7\)"),
                                          (np.zeros((3, 7)), r"shape \(3, 7\); expected \(4, 7\)"),
                                          (np.array([[0.0] * 7] * 3 + [[0.0] * 6 + [np.inf]]), "action of arm_3 is not finite"),
                                          ("x", "must be real numbers")])
def test_step_rows_refuses_bad_arrays_and_leaves_the_world_unchanged(bad, message):
    env = coop_marl.parallel_env()
    env.reset(seed=0)
    q = env.world.q.copy()
    with pytest.raises(ActionError, match=message):
        env.step_rows(bad)
    assert np.array_equal(env.world.q, q) and env.system.steps == 0
    with pytest.raises(ActionError, match="action_mode='send' use step()"):
        send = coop_marl.parallel_env(action_mode="send")
        send.reset(seed=0)
        send.step_rows(np.zeros((4, 7)))


def test_annotate_each_adds_to_what_annotate_gave_and_reaches_only_the_next_step():
    env = coop_marl.parallel_env()
    env.reset(seed=0)
    env.annotate("arm_0", {"first": 1})
    env.annotate_each(["arm_0", "arm_2"], [{"second": 2}, {"third": 3}])
    env.annotate("arm_2", {"fourth": 4})
    infos = env.step({a: np.zeros(7) for a in env.agents})[4]
    assert (infos["arm_0"]["first"], infos["arm_0"]["second"]) == (1, 2)
    assert (infos["arm_2"]["third"], infos["arm_2"]["fourth"]) == (3, 4) and "second" not in infos["arm_2"]
    assert not {"first", "second", "third"} & set(infos["arm_1"])
    later = env.step({a: np.zeros(7) for a in env.agents})[4]
    assert not {"first", "second", "third", "fourth"} & (set(later["arm_0"]) | set(later["arm_2"]))


@pytest.mark.parametrize("arms_per_world", [0, 2])
def test_a_closed_env_says_it_is_closed_whatever_the_actions(arms_per_world):
    """Before: step({}) on a closed env asked for the live agents' actions, which would not help."""
    env = coop_marl.parallel_env("ring4", arms_per_world=arms_per_world)
    env.reset(seed=0)
    env.close()
    for actions in ({}, {a: np.zeros(7) for a in env.agents}):
        with pytest.raises(coop_marl.WorldError, match=r"^step\(\) on a closed env; create a new env"):
            env.step(actions)
    with pytest.raises(coop_marl.WorldError, match=r"^step\(\) on a closed env"):
        env.unwrapped.step_rows(np.zeros((4, 7)))
