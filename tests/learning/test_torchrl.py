"""TorchRL's PettingZooWrapper across events and absent arms, and a BenchMARL MAPPO iteration."""

from __future__ import annotations

import numpy as np
import pytest

import coop_marl
from coop_marl.learning.wrappers import AllArms

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

# every arm present at reset; then a link drops, a delay starts, one arm leaves (no noise and no
# initial noise: the episode is the same whatever seed TorchRL resets with)
EVENTS = [{"kind": "link_down", "step": 2, "edge": [0, 1]}, {"kind": "delay", "step": 3, "delay": 2},
          {"kind": "leave", "step": 5, "arm": 2}]
JOIN = [{"kind": "leave", "step": 4, "arm": 5}, {"kind": "join", "step": 7, "arm": 7}]


def _zero_policy(td):
    td.set(("arm", "action"), torch.zeros(td["arm", "observation"].shape[:-1] + (7,)))
    return td


def _direct(env, steps, seed):
    """Observations and rewards of the coop_marl env itself under zero actions."""
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        obs, rew, *_ = env.step({a: np.zeros(7, dtype=np.float32) for a in env.agents})
        out.append((obs, rew, set(env.agents)))
    return out


def test_torchrl_rolls_out_across_events_and_matches_the_env():
    kw = dict(num_arms=6, topology="complete", max_cycles=8, events=EVENTS, init={"q_noise": 0.0})
    noisy = {**kw, "events": [*EVENTS, {"kind": "noise", "step": 3, "sigma": 0.01}], "init": {"q_noise": 0.1}}
    check_env_specs(PettingZooWrapper(env=coop_marl.parallel_env("ring4", **noisy), use_mask=True, categorical_actions=False))
    ref = _direct(coop_marl.parallel_env("ring4", **kw), 8, seed=3)
    assert "arm_2" not in ref[5][2] and "arm_2" in ref[3][2]
    agents = [f"arm_{i}" for i in range(6)]

    # TorchRL's own wrapper: right up to the leave, but a done agent makes its rollout reset the
    # whole env (every arm is back the step after), so an episode with a leave needs AllArms
    plain = PettingZooWrapper(env=coop_marl.parallel_env("ring4", **kw), use_mask=True, categorical_actions=False, seed=3)
    td = plain.rollout(8, policy=_zero_policy, break_when_any_done=False)
    for t in range(4):
        assert np.array_equal(td["next", "arm", "observation"][t].numpy(), np.stack([ref[t][0][a] for a in agents]))
    assert not td["next", "arm", "mask"][4, 2] and td["next", "arm", "mask"][5].all()

    env = PettingZooWrapper(env=AllArms(coop_marl.parallel_env("ring4", **kw)), categorical_actions=False, seed=3, done_on_any=False)
    check_env_specs(env)
    td = env.rollout(8, policy=_zero_policy, break_when_any_done=False)
    for t, (obs, rew, _) in enumerate(ref):
        active = td["next", "arm", "info", "active"][t].numpy()
        assert list(active) == [float(a in obs) for a in agents]  # arm_2's last step is 5
        for k, a in enumerate(agents):
            if a in obs:
                assert np.array_equal(td["next", "arm", "observation"][t, k].numpy(), obs[a])
                assert td["next", "arm", "reward"][t, k, 0].item() == pytest.approx(rew[a], rel=1e-6)
    assert td["next", "arm", "info", "tracking_error"].dtype == torch.float32  # infos numeric: no string ever
    assert td["next", "done"].numpy().ravel().tolist() == [False] * 7 + [True]
    # arm_2 left at step 5: done from then on, and its numbers cannot pass for a present arm's
    term = td["next", "arm", "terminated"].numpy()[..., 0]
    assert term[:, 2].tolist() == [False] * 4 + [True] * 4 and not term[:, [0, 1, 3, 4, 5]].any()
    gone = td["next", "arm", "info"][5:, 2]
    assert np.isnan(gone["tracking_error"].numpy()).all() and np.isnan(gone["manipulability"].numpy()).all()
    assert np.isnan(gone["min_obstacle_distance"].numpy()).all() and not gone["joint_limit_violation"].numpy().any()


def test_arms_absent_at_reset_need_all_arms_and_it_reports_them():
    scenario = dict(max_cycles=10, events=JOIN)
    with pytest.raises(KeyError, match="arm_7"):  # TorchRL reads every possible agent's infos at reset
        PettingZooWrapper(env=coop_marl.parallel_env("faults8", **scenario), use_mask=True, categorical_actions=False)
    env = PettingZooWrapper(env=AllArms(coop_marl.parallel_env("faults8", **scenario)), categorical_actions=False, seed=0,
                            done_on_any=False)
    check_env_specs(env)
    td = env.rollout(10, policy=_zero_policy, break_when_any_done=False)
    active = td["next", "arm", "info", "active"].numpy()
    obs = td["next", "arm", "observation"].numpy()
    steps = np.arange(1, 11)
    np.testing.assert_array_equal(active[:, 5], (steps <= 4).astype(np.float32))  # leaves at step 4, its last
    np.testing.assert_array_equal(active[:, 7], (steps >= 7).astype(np.float32))  # joins at step 7
    assert np.all(obs[active == 0] == 0) and np.all(np.any(obs[active == 1] != 0, axis=-1))
    assert np.all(td["next", "arm", "reward"].numpy()[..., 0][active == 0] == 0)
    assert td["next", "done"].numpy().ravel().tolist() == [False] * 9 + [True]
    term = td["next", "arm", "terminated"].numpy()[..., 0]
    assert term[:, 5].tolist() == [False] * 3 + [True] * 7  # done from its leave on
    assert not term[:, 7].any()  # absent until it joins: not done
    info = td["next", "arm", "info"]
    err, dist = info["tracking_error"].numpy(), info["min_obstacle_distance"].numpy()
    assert np.isnan(err[active == 0]).all() and np.isfinite(err[active == 1]).all()
    assert np.isnan(dist[active == 0]).all()
    # in the system: finite, at most the influence distance, which stands for "nothing within it"
    far = coop_marl.load_scenario("faults8").gains.d_influence
    direct, raw = coop_marl.parallel_env("faults8", **scenario), []
    direct.reset(seed=0)
    for _ in range(10):
        infos = direct.step({a: np.zeros(7, dtype=np.float32) for a in direct.agents})[4]
        raw += [i["min_obstacle_distance"] for i in infos.values()]
    assert np.isinf(raw).any() and np.isfinite(dist[active == 1]).all() and dist[active == 1].max() == pytest.approx(far)
    assert np.array_equal(np.sort(np.minimum(raw, far)).astype(np.float32), np.sort(dist[active == 1]))


def test_the_benchmarl_task_logs_the_arms_in_the_system_only():
    pytest.importorskip("benchmarl")
    from coop_marl.learning.benchmarl_task import CoopArmsClass, make_env

    env = make_env({"scenario": "faults8", "max_cycles": 10, "events": JOIN}, seed=0)
    td = env.rollout(10, policy=_zero_policy, break_when_any_done=False)
    logged = CoopArmsClass.log_info(td)
    info = td["next", "arm", "info"]
    live = info["active"].numpy() > 0.5
    assert logged["collection/arm/live/share"] == pytest.approx(live.mean())
    assert logged["collection/arm/live/tracking_error"] == pytest.approx(float(info["tracking_error"].numpy()[live].mean()), rel=1e-6)
    assert logged["collection/arm/live/min_obstacle_distance"] == pytest.approx(float(info["min_obstacle_distance"].numpy()[live].min()))
    assert np.isfinite(logged["collection/arm/live/tracking_error"]) and 0 < live.mean() < 1  # a leave and a join in there
    assert all(np.isfinite(v) for v in logged.values()), logged  # no ∞ in the logs


def test_a_benchmarl_mappo_iteration_runs_on_a_scenario_with_events(tmp_path):
    pytest.importorskip("benchmarl")
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from coop_marl.learning.benchmarl_task import CoopArmsTask, task

    assert CoopArmsTask.FAULTS8.get_task({"scenario": "faults8"}).max_steps(None) == coop_marl.load_scenario("faults8").max_cycles
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames, cfg.on_policy_collected_frames_per_batch = 200, 100
    cfg.on_policy_n_envs_per_worker, cfg.on_policy_minibatch_size, cfg.on_policy_n_minibatch_iters = 1, 50, 1
    cfg.loggers, cfg.evaluation, cfg.render, cfg.create_json = [], False, False, False
    cfg.checkpoint_interval, cfg.checkpoint_at_end, cfg.save_folder = 0, False, str(tmp_path)
    cfg.train_device = cfg.sampling_device = "cpu"
    exp = Experiment(task=task("faults8", max_cycles=50, events=JOIN), algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert exp.total_frames == 200 and exp.n_iters_performed == 2


def test_the_benchmarl_task_s_send_modes_decide_who_sends():
    pytest.importorskip("benchmarl")
    from coop_marl.learning.benchmarl_task import make_env

    env = make_env({"scenario": "ring4", "max_cycles": 6, "send": True}, seed=0)
    check_env_specs(env)
    assert env.action_spec["arm", "action"].shape[-1] == 8

    def arm0_talks(td):
        a = torch.zeros(td["arm", "observation"].shape[:-1] + (8,))
        a[..., 7] = -1.0
        a[..., 0, 7] = 1.0
        td.set(("arm", "action"), a)
        return td

    td = env.rollout(5, policy=arm0_talks)
    sent = td["next", "arm", "info", "messages_sent"].numpy().reshape(5, 4)
    assert (sent == [1, 0, 0, 0]).all()
    gate = make_env({"scenario": "ring4", "max_cycles": 6, "mode": "gate"}, seed=0)
    assert gate.action_spec["arm", "action"].shape[-1] == 1
    check_env_specs(gate)


def test_the_benchmarl_task_and_torchrl_s_env_take_a_train_split_with_a_new_draw_every_reset():
    pytest.importorskip("benchmarl")
    from coop_marl.learning.benchmarl_task import make_env, task
    from coop_marl.learning.randomise import STRIDE

    # copy 6 of nominal's iiwa split: 4 arms, and 2, 2, 1, 0 obstacles in its first draws (the state keeps one width)
    env = make_env({"scenario": "nominal:train@iiwa", "max_cycles": 3, "copy": 6}, seed=0)
    check_env_specs(env)
    seen = []
    for _ in range(3):
        td = env.rollout(3, policy=_zero_policy, break_when_any_done=True)
        s = env._env.unwrapped.scenario
        seen.append((s.name, s.robot, s.num_arms, len(s.obstacles)))
        assert td["state"].shape[-1] == env.observation_spec["state"].shape[-1]
    assert len({name for name, *_ in seen}) == 3 and {(r, n) for _, r, n, _ in seen} == {("iiwa", 4)}
    assert len({k for *_, k in seen}) > 1  # draws of other obstacle counts, one state width
    assert all(name.startswith("nominal:") and 1000 + 6 * STRIDE < int(name[8:].partition("[")[0]) < 1000 + 7 * STRIDE
               for name, *_ in seen)  # copy 6's train seeds

    t = task("channel:train@iiwa")
    assert t.max_steps(None) == coop_marl.load_scenario("channel:1000").max_cycles and t.name == "CHANNEL_TRAIN_IIWA"
    make = t.get_env_fun(2, True, 0, "cpu")
    a, b = make(), make()  # each env of the task draws its own sequence
    assert a._env.unwrapped.scenario.name != b._env.unwrapped.scenario.name
    assert a._env.unwrapped.scenario.robot == b._env.unwrapped.scenario.robot == "iiwa"
    with pytest.raises(coop_marl.errors.ScenarioError, match=r"draws \['iiwa', 'panda'\], not 'ur5'"):
        task("channel:train@ur5")
