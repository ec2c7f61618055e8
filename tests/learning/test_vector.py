"""coop_marl.vector_env: the native SB3 VecEnv over the arms of K scenario copies."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl.learning.vector import shares
from coop_marl.learning.wrappers import ResidualWrapper

pytest.importorskip("stable_baselines3")

EVENTS = [{"kind": "leave", "step": 4, "arm": 5}, {"kind": "join", "step": 7, "arm": 7}]


def _zeros(vec):
    return np.zeros((vec.num_envs, *vec.action_space.shape), dtype=np.float32)


def test_each_copy_is_the_wrapped_env_with_its_own_seed():
    vec = coop_marl.vector_env("ring4", 3, "residual", seed=10, max_cycles=50)
    obs = vec.reset()
    assert obs.shape == (12, vec.observation_space.shape[0])
    for c in range(3):
        ref = ResidualWrapper(coop_marl.parallel_env("ring4", max_cycles=50))
        first, _ = ref.reset(seed=10 + c)
        assert np.array_equal(obs[4 * c : 4 * c + 4], np.stack([first[a] for a in ref.possible_agents]))
    assert not np.array_equal(obs[0:4], obs[4:8])  # different seeds, different starts
    got, rng = [], np.random.default_rng(0)
    for _ in range(6):
        act = rng.uniform(-1, 1, _zeros(vec).shape).astype(np.float32)
        o, r, d, info = vec.step(act)
        got.append((act[4:8], o[4:8], r[4:8], info[4:8]))
    ref = ResidualWrapper(coop_marl.parallel_env("ring4", max_cycles=50))
    ref.reset(seed=11)
    for act, o, r, info in got:
        ro, rr, _, _, ri = ref.step({a: act[i] for i, a in enumerate(ref.possible_agents)})
        assert np.array_equal(o, np.stack([ro[a] for a in ref.possible_agents]))
        assert np.array_equal(r, np.array([rr[a] for a in ref.possible_agents], dtype=np.float32))
        timeless = [{k: v for k, v in d.items() if k != "qp_solve_time"} for d in (*info, *(ri[a] for a in ref.possible_agents))]
        assert timeless[:4] == timeless[4:]  # the wrapper's infos, each its arm's (but the clock)
        assert info[0]["qp_status"] == 0 and "projection_correction" in info[0]
    vec.close()


def test_auto_reset_reports_the_terminal_observation_and_truncation():
    vec = coop_marl.vector_env("ring4", 2, "scratch", seed=0, max_cycles=5)
    vec.reset()
    ref = ResidualWrapper(coop_marl.parallel_env("ring4", max_cycles=5), base="zero", scale=1.0)
    ref.reset(seed=1)
    for k in range(5):
        obs, _, dones, infos = vec.step(_zeros(vec))
        ro, *_ = ref.step({a: np.zeros(7) for a in ref.agents})
        if k < 4:
            assert not dones.any()
    assert dones.all()
    for i, a in enumerate(ref.possible_agents):
        assert np.array_equal(infos[4 + i]["terminal_observation"], ro[a])
        assert infos[4 + i]["TimeLimit.truncated"] is True
    first, _ = ref.reset()  # the copy's RNG continues: the same next episode
    assert np.array_equal(obs[4:8], np.stack([first[a] for a in ref.possible_agents]))
    vec.close()


def test_arms_that_leave_and_join_are_dead_sub_envs_between():
    vec = coop_marl.vector_env("faults8", 1, "residual", seed=0, events=EVENTS, max_cycles=10)
    obs = vec.reset()
    assert np.all(obs[7] == 0) and np.any(obs[5] != 0)  # arm_7 joins later
    for step in range(1, 11):
        obs, rewards, dones, infos = vec.step(_zeros(vec))
        if step < 4:
            assert not dones.any() and np.all(obs[7] == 0) and rewards[7] == 0
        if step == 4:  # arm_5 leaves: its episode ends with its last real observation
            assert dones[5] and np.any(infos[5]["terminal_observation"] != 0) and not infos[5]["TimeLimit.truncated"]
            assert np.all(obs[5] == 0) and dones.sum() == 1
            assert infos[5]["episode"]["l"] == 4  # its life: steps 1..4
        if 4 < step < 7:
            assert np.all(obs[5] == 0) and rewards[5] == 0 and not dones.any()
        if step == 7:  # arm_7 joins: its dead stretch ends, its first real observation follows
            assert dones[7] and np.all(infos[7]["terminal_observation"] == 0) and np.any(obs[7] != 0)
            assert "episode" not in infos[7]  # a dead stretch is no episode
            assert dones.sum() == 1
    assert dones.all()  # truncation at max_cycles ends every sub-env, the dead arm_5 too
    vec.close()


def _same_info(a: dict, b: dict) -> bool:
    """Two sub-envs' infos alike but for wall times (the QP's solve time, the Monitor record's "t")."""
    strip = lambda d: {k: ({**v, "t": None} if k == "episode" else v) for k, v in d.items() if k != "qp_solve_time"}  # noqa: E731
    x, y = strip(a), strip(b)
    return x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) if isinstance(x[k], np.ndarray) else x[k] == y[k] for k in x)


@pytest.mark.parametrize("workers", [1, 2, 3])  # 3 copies: shares [2, 1], [1, 1, 1] and [0, 1, 1, 1] (none here)
def test_worker_processes_give_the_same_steps(workers):
    kw = dict(seed=3, max_cycles=6, events=EVENTS)
    here = coop_marl.vector_env("faults8", 3, "residual", **kw)
    there = coop_marl.vector_env("faults8", 3, "residual", workers=workers, **kw)
    assert np.array_equal(here.reset(), there.reset())
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(8):  # across an auto-reset
        a = rng.uniform(-1, 1, (here.num_envs, 7)).astype(np.float32)
        x, y = here.step(a), there.step(a)
        for u, v in zip(x[:3], y[:3]):
            assert np.array_equal(u, v)
        assert len(x[3]) == len(y[3]) == here.num_envs and all(_same_info(i, j) for i, j in zip(x[3], y[3]))
        ended += sum("episode" in i for i in x[3])
    assert ended  # the infos compared include the lives that end
    assert all(np.array_equal(u, v) for u, v in zip(here.env_method("state"), there.env_method("state")))  # copies in order
    here.close()
    there.close()


def test_actions_of_the_wrong_shape_are_refused_by_name_before_any_copy_steps():
    vec = coop_marl.vector_env("ring4", 2, "residual", seed=1, workers=0)
    vec.reset()
    before = vec.copy_method("state")
    for bad in (np.zeros(7, dtype=np.float32), np.zeros((vec.num_envs * 7,), dtype=np.float32),
                np.zeros((vec.num_envs, 6), dtype=np.float32), np.zeros((2, 4, 7), dtype=np.float32)):
        with pytest.raises(coop_marl.CoopMarlError, match=rf"actions of shape \({bad.shape[0]},.*expected \(8, 7\), one row per arm"):
            vec.step(bad)
    assert all(np.array_equal(u, v) for u, v in zip(vec.copy_method("state"), before))  # nothing stepped
    obs = vec.step(np.zeros((vec.num_envs, 7), dtype=np.float32))[0]
    assert obs.shape[0] == vec.num_envs
    vec.close()


def test_a_bad_action_in_this_process_s_share_leaves_the_workers_pipes_in_step():
    vec = coop_marl.vector_env("ring4", 3, "residual", seed=1, workers=1)  # shares [2, 1]
    vec.reset()
    before = vec.copy_method("state")
    a = np.zeros((vec.num_envs, 7), dtype=np.float32)
    a[0, 0] = np.nan  # copy 0: this process's share
    with pytest.raises(coop_marl.CoopMarlError, match="not finite"):
        vec.step(a)
    after = vec.copy_method("state")  # a reply still in the pipe would come back here instead
    assert len(after) == 3 and all(isinstance(x, np.ndarray) and x.shape == before[0].shape for x in after)
    assert np.array_equal(after[0], before[0]) and not np.array_equal(after[2], before[2])  # the worker's copy stepped
    obs, rewards, dones, infos = vec.step(np.zeros_like(a))
    assert obs.shape[0] == len(infos) == vec.num_envs
    vec.close()


def test_a_bad_action_in_a_worker_s_share_raises_its_error_here_and_the_worker_goes_on():
    vec = coop_marl.vector_env("ring4", 3, "residual", seed=1, workers=1)  # shares [2, 1]: copy 2 in the worker
    vec.reset()
    a = np.zeros((vec.num_envs, 7), dtype=np.float32)
    a[vec.offsets[2] + 1, 3] = np.inf
    with pytest.raises(coop_marl.CoopMarlError, match="not finite"):  # the worker's own error, not its pipe's EOFError
        vec.step(a)
    with pytest.raises(AttributeError, match="no_such_method"):  # raised in both shares; every reply taken
        vec.copy_method("no_such_method")
    states = vec.copy_method("state")
    assert len(states) == 3 and all(isinstance(x, np.ndarray) and x.shape == states[0].shape for x in states)
    obs, rewards, dones, infos = vec.step(np.zeros_like(a))  # the worker still steps
    assert obs.shape[0] == len(infos) == vec.num_envs and np.isfinite(obs).all()
    vec.close()


def test_a_worker_that_died_is_named_not_an_eof():
    vec = coop_marl.vector_env("ring4", 2, "raw", seed=1, workers=1)
    vec.reset()
    vec._procs[0].kill()
    vec._procs[0].join(timeout=10)
    with pytest.raises(coop_marl.CoopMarlError, match="worker process 1 of 1 ended unexpectedly"):
        vec.step(np.zeros((vec.num_envs, 7), dtype=np.float32))
    vec.close()  # closes what is left without hanging on the dead worker


@pytest.mark.parametrize("num_envs, workers, split", [
    (8, 0, [8]), (8, 1, [4, 4]), (8, 2, [3, 3, 2]), (3, 2, [1, 1, 1]), (2, 2, [0, 1, 1]), (1, 1, [0, 1]), (7, 3, [2, 2, 2, 1]),
])
def test_the_copies_are_shared_out_evenly_this_process_first(num_envs, workers, split):
    assert shares(num_envs, workers) == split


def test_a_mix_of_scenarios_steps_each_copy_as_its_own_scenario():
    kw = dict(seed=5, max_cycles=4)
    vec = coop_marl.vector_env(["ring4", "star6"], 3, "residual", workers=2, **kw)  # ring4, star6, ring4
    assert vec.sizes == [4, 6, 4] and vec.num_envs == 14 and list(vec.offsets) == [0, 4, 10, 14]
    obs = vec.reset()
    refs = [ResidualWrapper(coop_marl.parallel_env(name, max_cycles=4)) for name in ("ring4", "star6", "ring4")]
    returns = np.zeros(14)
    for c, ref in enumerate(refs):
        first, _ = ref.reset(seed=5 + c)
        assert np.array_equal(obs[vec.offsets[c] : vec.offsets[c + 1]], np.stack([first[a] for a in ref.possible_agents]))
    rng = np.random.default_rng(1)
    for t in range(4):
        act = rng.uniform(-1, 1, (14, 7)).astype(np.float32)
        obs, rew, dones, infos = vec.step(act)
        for c, ref in enumerate(refs):
            lo = vec.offsets[c]
            ro, rr, *_ = ref.step({a: act[lo + k] for k, a in enumerate(ref.possible_agents)})
            assert np.array_equal(rew[lo : vec.offsets[c + 1]], np.array([rr[a] for a in ref.possible_agents], dtype=np.float32))
        returns += rew
        assert dones.all() == (t == 3)
    # SB3's Monitor record at each arm's episode end: the rewards summed, the steps counted
    for k in range(14):
        assert infos[k]["episode"]["l"] == 4
        assert infos[k]["episode"]["r"] == pytest.approx(returns[k], rel=1e-6)
    assert vec.env_method("state", indices=[5])[0].shape == refs[1].unwrapped.state().shape
    vec.close()


def test_a_mix_must_share_the_robot_and_the_slots():
    with pytest.raises(coop_marl.CoopMarlError, match="share one robot: 'ring4' has the iiwa, 'panda4' the panda"):
        coop_marl.vector_env(["ring4", "panda4"], 2)
    star = coop_marl.load_scenario("star6", neighbor_slots=7)
    with pytest.raises(coop_marl.CoopMarlError, match="'ring4' has 6 neighbour slots, 'star6' 7"):
        coop_marl.vector_env(["ring4", star], 2)


@pytest.mark.parametrize("kwargs, message", [
    (dict(mode="magic"), r"mode = 'magic'; expected one of"),
    (dict(num_envs=0), r"num_envs = 0 must be a positive integer"),
    (dict(workers=5, num_envs=2), r"workers = 5 must be an integer in 0..num_envs \(2\)"),
    (dict(mode="safety", base="qp_observer"), r"base = 'qp_observer' is for mode 'residual'"),
    (dict(action_penalty=-0.1), r"action_penalty = -0.1 must be a number >= 0"),
])
def test_bad_arguments(kwargs, message):
    with pytest.raises(coop_marl.CoopMarlError, match=message):
        coop_marl.vector_env("ring4", **{"num_envs": 1, **kwargs})


def test_ppo_trains_on_it():
    from stable_baselines3 import PPO

    vec = coop_marl.vector_env("ring4", 2, "residual", base="qp_observer", seed=0, max_cycles=20)
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    vec.close()


def test_the_core_install_imports_without_sb3_and_says_what_the_vector_env_needs():
    import subprocess
    import sys

    code = ("import sys; sys.modules['stable_baselines3'] = None\n"
            "import coop_marl\n"
            "env = coop_marl.parallel_env('ring4', max_cycles=2); env.reset(seed=0)\n"
            "try:\n    coop_marl.vector_env('ring4', 1)\nexcept coop_marl.CoopMarlError as e:\n    print('ERR', e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "ERR coop_marl.vector_env is a stable-baselines3 VecEnv and needs it: pip install 'coop-marl[rl]'" in out.stdout


def test_a_negative_seed_is_refused_before_any_worker_starts_and_by_seed():
    import multiprocessing

    with pytest.raises(coop_marl.SeedError, match=r"vector_env: seed = -1; expected None or a whole number >= 0"):
        coop_marl.vector_env("ring4", 2, "raw", seed=-1, workers=1)
    assert not multiprocessing.active_children()
    vec = coop_marl.vector_env("ring4", 1, "raw")
    with pytest.raises(coop_marl.SeedError, match=r"vector_env.seed: seed = -3"):
        vec.seed(-3)
    assert vec.seed(np.int64(5)) == [5] * 4
    vec.close()


def test_seed_returns_one_seed_per_sub_env():
    vec = coop_marl.vector_env(["ring4", "star6"], num_envs=2, mode="raw")
    seeds = vec.seed(3)
    assert len(seeds) == vec.num_envs == 10
    assert seeds == [3] * 4 + [4] * 6  # an arm's seed is its copy's
    vec.close()


def test_workers_without_a_main_guard_name_the_guard(tmp_path):
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text("import coop_marl\nvec = coop_marl.vector_env('ring4', num_envs=2, mode='raw', workers=1)\nvec.close()\n")
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert run.returncode != 0
    last = run.stderr.strip().splitlines()[-1]
    assert "CoopMarlError" in last and 'if __name__ == "__main__":' in last and "workers=0" in last


def test_the_action_penalty_prices_each_arm_s_own_action():
    kw = dict(seed=2, max_cycles=8, events=EVENTS)
    plain, priced = coop_marl.vector_env("faults8", 2, "residual", **kw), coop_marl.vector_env("faults8", 2, "residual",
                                                                                                action_penalty=0.3, **kw)
    assert np.array_equal(plain.reset(), priced.reset())
    rng = np.random.default_rng(1)
    for _ in range(10):  # arms leave and join, and an auto-reset
        a = rng.uniform(-1, 1, (plain.num_envs, 7)).astype(np.float32)
        (o1, r1, d1, _), (o2, r2, d2, _) = plain.step(a), priced.step(a)
        live = np.any(o1 != 0, axis=1) | d1  # a sub-env that stepped a live arm this step
        assert np.array_equal(o1, o2) and np.array_equal(d1, d2)  # the penalty changes the reward only
        expected = r1 - np.where(r1 != 0, 0.3 * np.mean(a.astype(np.float64) ** 2, axis=1), 0.0)
        np.testing.assert_allclose(r2, expected, rtol=1e-6, atol=1e-7)
        assert np.all(r2[live & (r1 != 0)] < r1[live & (r1 != 0)])
    plain.close()
    priced.close()


@pytest.mark.parametrize("workers", [0, 1])
def test_the_critic_state_is_the_team_mean_and_max_of_the_live_arms(workers):
    kw = dict(seed=4, max_cycles=6, events=EVENTS)
    own = coop_marl.vector_env("faults8", 2, "residual", **kw)
    team = coop_marl.vector_env("faults8", 2, "residual", critic_state=True, workers=workers, **kw)
    d = own.observation_space.shape[0]
    assert team.observation_space.shape == (3 * d,) and team.actor_dim == d == own.actor_dim
    obs, full = own.reset(), team.reset()
    rng = np.random.default_rng(5)
    for _ in range(9):  # arm_7 dead at first, arm_5 leaves at step 4, auto-reset after 6
        assert np.array_equal(full[:, :d], obs)
        for c in range(2):
            rows = slice(8 * c, 8 * c + 8)
            live = np.any(obs[rows] != 0, axis=1)
            mean, top = obs[rows][live].mean(axis=0), obs[rows][live].max(axis=0)
            np.testing.assert_allclose(full[rows][live, d : 2 * d], np.broadcast_to(mean, (live.sum(), d)), rtol=1e-6, atol=1e-7)
            np.testing.assert_array_equal(full[rows][live, 2 * d :], np.broadcast_to(top, (live.sum(), d)))
            assert np.all(full[rows][~live] == 0)  # a dead sub-env: all zeros
        a = rng.uniform(-1, 1, (own.num_envs, 7)).astype(np.float32)
        (obs, _, d1, i1), (full, _, d2, i2) = own.step(a), team.step(a)
        assert np.array_equal(d1, d2)
        for k in np.flatnonzero(d1):
            t1, t2 = i1[k]["terminal_observation"], i2[k]["terminal_observation"]
            assert t2.shape == (3 * d,) and np.array_equal(t2[:d], t1)
            assert np.all(t2 == 0) if np.all(t1 == 0) else np.any(t2[d:] != 0)
    own.close()
    team.close()


@pytest.mark.parametrize("wrap", ["residual", "scratch", "safety"])
def test_the_wrappers_step_rows_is_their_step_as_arrays(wrap):
    from coop_marl.learning.wrappers import SafetyWrapper

    def make():
        env = coop_marl.parallel_env("faults8", events=EVENTS, max_cycles=9)
        if wrap == "safety":
            return SafetyWrapper(env)
        return ResidualWrapper(env) if wrap == "residual" else ResidualWrapper(env, base="zero", scale=1.0)

    by_dict, by_rows, into = make(), make(), make()
    for env in (by_dict, by_rows, into):
        env.reset(seed=2)
    rng = np.random.default_rng(1)
    raw = by_dict.unwrapped
    while raw.agents:
        a = rng.uniform(-1.2, 1.2, (len(raw.agents), 7))
        obs, rew, term, trunc, infos = by_dict.step(dict(zip(raw.agents, a)))
        rows = by_rows.step_rows(a)
        if wrap != "safety":  # the residual wrapper writes into the rows it is given, the unreported ones zeros
            given = np.full(into.rows_shape, 7.0, dtype=np.float32)
            written = into.step_rows(a, out=given)
            assert written.observations is given and np.array_equal(given, rows.observations)
            assert np.all(given[np.setdiff1d(np.arange(len(given)), rows.arms)] == 0)
            tail = rows.observations[rows.arms, -7:]  # u_base / θ̇max: the QP's, or the zero policy's from scratch
            assert np.all(tail == 0) if wrap == "scratch" else np.any(tail != 0) or not into.unwrapped.agents
        assert list(obs) == rows.agents
        for name, i in zip(rows.agents, rows.arms.tolist()):
            assert np.array_equal(obs[name], rows.observations[i])
            assert (rew[name], term[name], trunc[name]) == (rows.rewards[i], rows.terminated[i], rows.truncated)
            assert {k: v for k, v in infos[name].items() if k != "qp_solve_time"} == {
                k: v for k, v in rows.infos[name].items() if k != "qp_solve_time"}
        assert by_rows.unwrapped.agents == raw.agents
    with pytest.raises(coop_marl.ActionError, match="every agent is done"):
        by_rows.step_rows(np.zeros((0, 7)))
    if wrap != "safety":
        into.reset(seed=2)
        before = into.unwrapped.state()
        with pytest.raises(ValueError, match=r"out has shape \(8, 122\) and dtype float64; expected \(8, 116\) float32"):
            into.step_rows(np.zeros((7, 7)), out=np.zeros((8, 122)))
        assert np.array_equal(into.unwrapped.state(), before)  # refused before the step
    by_rows.reset(seed=2)
    with pytest.raises(coop_marl.ActionError, match="3 action rows for the 7 agents"):
        by_rows.step_rows(np.zeros((3, 7)))
