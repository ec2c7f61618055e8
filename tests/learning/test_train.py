"""coop-marl train: the hyper-parameter file, resumable runs, learning curves, provenance."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.benchmark.rollout import Job, run_episode
from coop_marl.cli import main
from coop_marl.learning import checkpoint
from coop_marl.learning import train as tr

pytest.importorskip("stable_baselines3")
TINY = ["--set", "n_steps=32", "batch_size=64", "n_epochs=1", "save_every=256", "num_envs=1", "--no-progress"]


def _config(run):
    return json.loads((run / "config.json").read_text())


@pytest.mark.slow
def test_train_writes_a_run_the_leaderboard_reads_and_resumes_it(tmp_path, capsys, monkeypatch):
    import tempfile

    out, scratch = tmp_path / "runs", tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    assert main(["train", "--scenarios", "ring4", "star6", "--mix", "--algorithms", "residual_ppo_observer",
                 "--steps", "300", "--out", str(out), *TINY]) == 0
    assert not list(scratch.glob("SB3-*"))  # no empty logger folder of SB3 left in the temp dir
    run = out / "residual_ppo_observer_ring4+star6_s0"
    said = capsys.readouterr()
    # the budget as trained, and why the curve has no return (ring4's episodes are 500 steps, 96 ran)
    assert "a budget of 300 agent-steps (rounded up to whole rollouts)" in said.err
    assert f"{run}: 384 agent-steps (budget 300, rounded up to whole rollouts of 128 agent-steps)" in said.out
    assert "3 of 3 curve points have no finished training episode (return_mean nan: no episode ended in training)" in said.out
    cfg = _config(run)
    # a mix: copy 0 is ring4 (4 arms); 32 steps per rollout, so 128 agent-steps a rollout, 3 rollouts
    assert cfg["agent_steps"] == 384 and cfg["trained_on"] == ["ring4", "star6"]
    assert cfg["scenario_digests"] == [tr.training_scenario(coop_marl.load_scenario(n), cfg["hyperparams"]).digest()
                                       for n in ("ring4", "star6")]
    assert cfg["base"] == "qp_observer" and cfg["robot"] == "iiwa" and cfg["neighbor_slots"] == 6
    assert cfg["hyperparams_version"] == tr.hyperparameters("residual_ppo_observer", "x")[0]
    assert cfg["hyperparams"]["n_steps"] == 32 and cfg["agent_steps_per_second"] > 0
    curve = tr.read_curve(run)
    assert curve["agent_steps"] == [128.0, 256.0, 384.0]
    assert (run / "curve.png").is_file() and (out / "curves.png").is_file()
    # the evaluation points: at the save after 256 agent-steps and at the end, on every training scenario
    evals = tr.read_evals(run)
    assert [(e["agent_steps"], e["scenario"]) for e in evals] == [(256, "ring4"), (256, "star6"), (384, "ring4"), (384, "star6")]
    star6 = tr.training_scenario(coop_marl.load_scenario("star6"), cfg["hyperparams"])  # with the run's reward
    again = run_episode(Job("residual_ppo_observer", star6, tr.EVAL_SEED, checkpoint=str(run)))
    assert evals[-1]["final_error_mm"] == again.metrics["final_error_mm"] and evals[-1]["team_return"] == again.metrics["team_return"]

    # resuming continues the step count and appends to the curve; a complete run is skipped
    assert main(["train", "--scenarios", "ring4", "star6", "--mix", "--algorithms", "residual_ppo_observer",
                 "--steps", "600", "--out", str(out), *TINY]) == 0
    cfg2 = _config(run)
    assert cfg2["agent_steps"] == 640
    assert tr.read_curve(run)["agent_steps"] == [128.0, 256.0, 384.0, 512.0, 640.0]
    assert [e["agent_steps"] for e in tr.read_evals(run)][4:] == [640, 640]  # resumed: the next save is save_every on
    assert cfg2["train_seconds"] > cfg["train_seconds"]
    mtime = (run / "model.zip").stat().st_mtime_ns
    assert main(["train", "--scenarios", "ring4", "star6", "--mix", "--algorithms", "residual_ppo_observer",
                 "--steps", "600", "--out", str(out), *TINY]) == 0
    assert (run / "model.zip").stat().st_mtime_ns == mtime

    # the leaderboard evaluates it, says what it was trained on, and where it transfers
    capsys.readouterr()
    board = tmp_path / "board"
    assert main(["leaderboard", "--scenarios", "ring4", "--policies", f"residual_ppo={run}", "--out", str(board)]) == 2
    assert "not on 'qp'; evaluate it as residual_ppo_observer=" in capsys.readouterr().err  # and nothing ran
    assert not board.exists()
    assert main(["leaderboard", "--scenarios", "ring4", "grid9", "--policies", "qp_observer", f"residual_ppo_observer={run}",
                 "--seeds", "0", "--max-cycles", "20", "--out", str(board), "--no-progress"]) == 0
    data = json.loads((board / "results.json").read_text())
    assert {(r["policy"], r["scenario"]) for r in data["records"]} == {
        (p, s) for p in ("qp_observer", "residual_ppo_observer") for s in ("ring4", "grid9")}
    assert data["meta"]["trained_on"] == {"residual_ppo_observer": {"ring4": ["ring4", "star6"], "grid9": ["ring4", "star6"]}}
    table = (board / "leaderboard.md").read_text()
    ring4, grid9 = table.split("## grid9")[0], table.split("## grid9")[1].split("## Transfer")[0]
    assert "| residual_ppo_observer | this + star6 |" in ring4 and "| qp_observer | – |" in ring4
    assert "| residual_ppo_observer | ring4 and star6 |" in grid9
    transfer = table.split("## Transfer")[1]
    final = {r["policy"]: r["value"] for r in data["records"] if r["scenario"] == "grid9" and r["metric"] == "final_error_mm"}
    line = next(x for x in transfer.splitlines() if x.startswith("| grid9 |"))
    assert line.startswith(f"| grid9 | residual_ppo_observer | ring4, star6 | {final['residual_ppo_observer']:.3g} | "
                           f"{final['qp_observer']:.3g} | qp_observer |")
    assert "| ring4 |" not in transfer  # trained there: not a transfer


@pytest.mark.slow
def test_a_resumed_run_refuses_other_hyper_parameters(tmp_path, capsys):
    out = tmp_path / "runs"
    base = ["train", "--scenarios", "ring4", "--algorithms", "ppo", "--steps", "100", "--out", str(out)]
    assert main([*base, *TINY]) == 0
    capsys.readouterr()
    assert main([*base, "--set", "n_steps=64", "batch_size=64", "n_epochs=1", "num_envs=1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "other hyper-parameters (n_steps: 32 then, 64 now" in err and "--restart" in err
    assert main([*base, "--restart", "--set", "n_steps=64", "batch_size=64", "n_epochs=1", "num_envs=1", "--no-progress"]) == 0
    assert _config(out / "ppo_ring4_s0")["agent_steps"] == 256  # one rollout of 64 steps × 4 arms
    assert tr.read_curve(out / "ppo_ring4_s0")["agent_steps"] == [256.0]  # the old curve went with the old run


def test_hyper_parameters_come_from_the_file_with_per_label_overrides(tmp_path):
    text = tr.HYPERPARAMS.read_text().replace(f"version = {tr.hyperparameters('ppo', 'x')[0]}", "version = 7")
    text += "\n[ppo.ring4]\nlearning_rate = 1.0e-3\nnum_envs = 3\n"
    path = tmp_path / "hp.toml"
    path.write_text(text)
    version, ring = tr.hyperparameters("ppo", "ring4", path)
    _, star = tr.hyperparameters("ppo", "star6", path)
    assert version == 7 and ring["learning_rate"] == 1.0e-3 and ring["num_envs"] == 3
    assert star["learning_rate"] == 3.0e-4 and star["num_envs"] == 8
    spec = tr.RunSpec.make("ppo", ["ring4"], seed=4, hyperparams=path, n_epochs=2)
    assert spec.params["n_epochs"] == 2 and spec.params["num_envs"] == 3 and spec.name == "ppo_ring4_s4"


@pytest.mark.parametrize("edit, message", [
    ("\n[ppo.ring4]\nlearnig_rate = 1.0\n", r"unknown hyper-parameter 'learnig_rate' \(did you mean 'learning_rate'\?\); valid keys"),
    ("\n[ppo.ring4]\nnum_envs = 0\n", r"num_envs = 0; expected int >= 1"),
    ("\n[ppo.ring4]\nworkers = -1\n", r"workers = -1; expected int >= 0 \(0 steps the copies in the training process\)"),
    ("\n[ppo.ring4]\nnet_arch = []\n", r"net_arch = \[\]; expected a list of positive widths"),
    ("\n[ppo.ring4]\ngamma = 'high'\n", r"gamma = 'high'; expected float"),
    ("\n[ppo.ring4]\nerror_form = 'cubic'\n", r"error_form = 'cubic'; expected one of \['scenario', 'linear', 'log'\]"),
    ("\n[ppo.ring4]\naction_penalty = -1.0\n", r"action_penalty = -1.0; expected a number >= 0"),
    ("\n[ppo.ring4]\ncritic_warmup = -5\n", r"critic_warmup = -5; expected int >= 0"),
    ("\n[ppo.ring4]\nnum_envs = 2\nworkers = 3\n", r"workers = 3 is more than num_envs = 2; expected at most one worker "
                                                  r"process per copy \(0\.\.2\): lower workers or raise num_envs"),
])
def test_bad_hyper_parameters_are_named(tmp_path, edit, message):
    path = tmp_path / "hp.toml"
    path.write_text(tr.HYPERPARAMS.read_text() + edit)
    with pytest.raises(coop_marl.CoopMarlError, match=message):
        tr.hyperparameters("ppo", "ring4", path)


def test_an_unknown_algorithm_names_the_nearest_one():
    from coop_marl.learning import algorithms

    with pytest.raises(coop_marl.CoopMarlError, match=r"algorithm 'residual_pp' \(did you mean 'residual_ppo'\?\); expected one of"):
        algorithms.get("residual_pp")
    with pytest.raises(coop_marl.CoopMarlError, match=r"algorithm 'sac'; expected one of \['residual_ppo'"):
        algorithms.get("sac")  # nothing near: no hint


def test_an_override_of_num_envs_below_the_file_s_workers_is_refused_not_cut():
    with pytest.raises(coop_marl.CoopMarlError, match=r"workers = 3 is more than num_envs = 2"):
        tr.RunSpec.make("ppo", ["ring4"], num_envs=2, workers=3)
    assert tr.RunSpec.make("ppo", ["ring4"], num_envs=2, workers=2).params["workers"] == 2  # one per copy: allowed


def test_bad_train_arguments_exit_2_with_the_fix(tmp_path, capsys):
    assert main(["train", "--algorithms", "sac", "--out", str(tmp_path)]) == 2
    assert ("--algorithms 'sac': expected some of ['residual_ppo', 'residual_ppo_observer', 'ppo', 'residual_a2c_observer', "
            "'residual_mappo_observer', 'gate_mappo', 'residual_ppo_graph', 'residual_mappo_graph']") in capsys.readouterr().err
    assert main(["train", "--set", "lr=1", "--out", str(tmp_path)]) == 2
    assert "--set 'lr=1': expected KEY=VALUE" in capsys.readouterr().err
    assert main(["train", "--scenarios", "ring4", "panda4", "--mix", "--out", str(tmp_path)]) == 2
    assert "share one robot" in capsys.readouterr().err


@pytest.mark.slow
def test_a_policy_trained_on_ring4_acts_on_other_graphs_and_sizes_and_says_it_transfers(tmp_path):
    import warnings

    from coop_marl.errors import TransferWarning

    spec = tr.RunSpec.make("residual_ppo", ["ring4"], total_steps=128, n_steps=32, batch_size=64, n_epochs=1, num_envs=1)
    run = tr.train(spec, tmp_path, progress=False)
    assert _config(run)["envelope"] == {"max_degree": 2, "num_arms": [4, 4], "physics": ["kinematic"], "conditions": []}
    with warnings.catch_warnings():
        warnings.simplefilter("error", TransferWarning)  # inside its envelope: no warning
        assert policies.make("residual_ppo", coop_marl.parallel_env("ring4", max_cycles=3), path=str(run)).transfer == []
    expected = {"star6": [r"graph degree 5 \(trained up to 2\)", r"6 arms \(trained on 4–4\)"],
                "grid9": [r"graph degree 4 \(trained up to 2\)", r"9 arms"],
                "line100": [r"100 arms \(trained on 4–4\)"],
                "lossy6": [r"conditions \['channel'\] it never trained on"],
                "mismatch4": [r"dynamic physics \(trained on kinematic\)"]}
    for name, why in expected.items():
        env = coop_marl.parallel_env(name, max_cycles=3)
        with pytest.warns(TransferWarning, match=rf"acts on {name}-v0 outside its training envelope: .*{why[0]}") as seen:
            policies.make("residual_ppo", env, path=str(run))
        assert all(re.search(w, str(seen[0].message)) for w in why), str(seen[0].message)
    for name in ("star6", "grid9", "line100"):
        env = coop_marl.parallel_env(name, max_cycles=3)
        with pytest.warns(TransferWarning):
            policy = policies.make("residual_ppo", env, path=str(run))
        obs, _ = env.reset(seed=0)
        acts = policy(obs)
        assert sorted(acts) == sorted(env.agents) and all(np.all(np.isfinite(a)) for a in acts.values())
        env.step(acts)


def test_the_baseline_script_is_the_same_run(tmp_path):
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "baselines" / "residual_ppo.py"
    spec = importlib.util.spec_from_file_location("residual_ppo", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["residual_ppo"] = module
    spec.loader.exec_module(module)
    args = module.parse(["--base", "qp_observer", "--total-steps", "128", "--n-steps", "32", "--batch-size", "64",
                         "--n-epochs", "1", "--num-envs", "1", "--net-arch", "16,16", "--out", str(tmp_path), "--no-progress"])
    run = module.run(args)
    cfg = _config(run)
    assert run.name == "residual_ppo_observer_ring4_s0" and cfg["base"] == "qp_observer"
    assert cfg["hyperparams"]["net_arch"] == [16, 16] and cfg["agent_steps"] == 128


@pytest.mark.slow
def test_one_leaderboard_row_over_several_training_seeds(tmp_path, capsys):
    runs = [tr.train(tr.RunSpec.make("residual_ppo", [name], seed=seed, total_steps=128, n_steps=32, batch_size=64,
                                     n_epochs=1, num_envs=1, learning_rate=0.05, critic_warmup=0), tmp_path / "runs", progress=False)
            for name, seed in (("ring4", 0), ("ring4", 1), ("star6", 0))]

    def board(policy, seeds, out):
        assert main(["leaderboard", "--scenarios", "ring4", "--policies", policy, "--seeds", *map(str, seeds),
                     "--max-cycles", "15", "--out", str(tmp_path / out), "--no-progress"]) == 0
        recs = json.loads((tmp_path / out / "results.json").read_text())["records"]
        return {(r["seed"], r["metric"]): r["value"] for r in recs if r["metric"] != "controller_us"}

    both = board(f"residual_ppo={runs[0]},{runs[1]}", [0, 1], "both")
    first, second = board(f"residual_ppo={runs[0]}", [0], "first"), board(f"residual_ppo={runs[1]}", [1], "second")
    assert both == {**first, **second}  # evaluation seed 0 on the seed-0 run, seed 1 on the seed-1 run
    assert first[(0, "final_error_mm")] != board(f"residual_ppo={runs[1]}", [0], "swap")[(0, "final_error_mm")]
    capsys.readouterr()
    assert main(["leaderboard", "--scenarios", "ring4", "--policies", f"residual_ppo={runs[0]},{runs[2]}",
                 "--out", str(tmp_path / "mixed")]) == 2
    assert "must share their training scenarios" in capsys.readouterr().err


def test_rollouts_are_collected_on_one_torch_thread_and_learned_from_on_the_given_number():
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from coop_marl.learning.train import rollout_clock

    seen = {"collecting": set(), "learning": set()}

    class Probe(BaseCallback):
        def _on_step(self) -> bool:
            seen["collecting"].add(torch.get_num_threads())
            return True

        def _on_rollout_end(self) -> None:  # after the clock's: what PPO's epochs will run on
            seen["learning"].add(torch.get_num_threads())

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(3)
        vec = coop_marl.vector_env("ring4", 1, "residual", seed=0)
        model = PPO("MlpPolicy", vec, n_steps=8, batch_size=32, n_epochs=1, device="cpu", seed=0)
        clock = rollout_clock(learn_threads=2)
        t0 = time.perf_counter()
        model.learn(total_timesteps=64, callback=[clock, Probe()])
        end = time.perf_counter()
        vec.close()
    finally:
        torch.set_num_threads(before)
    assert seen == {"collecting": {1}, "learning": {2}} and clock.collecting > 0
    assert t0 < clock.first_start and clock.collecting < end - clock.first_start  # learning after the last rollout


def test_learning_threads_default_to_the_cores_this_process_may_use(monkeypatch):
    from coop_marl.learning import train as training
    from coop_marl.learning.train import RunSpec, train

    for cores, expected in (({0}, 1), ({0, 1, 2}, 3), (set(range(16)), 4)):
        monkeypatch.setattr(training.os, "sched_getaffinity", lambda pid, c=cores: c, raising=False)
        assert training.default_learn_threads() == expected
    spec = RunSpec.make("residual_ppo", ["ring4"], 0, None, total_steps=64)
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match=rf"learn_threads = {bad!r}: expected a whole number >= 1"):
            train(spec, "unused", learn_threads=bad)


def test_the_foreach_adam_of_coop_marl_train_learns_the_same_numbers_as_the_default():
    import torch
    from stable_baselines3 import PPO

    params = []
    for optimizer_kwargs in ({}, {"foreach": True}):
        vec = coop_marl.vector_env("ring4", 1, "residual", seed=0)
        model = PPO("MlpPolicy", vec, n_steps=16, batch_size=32, n_epochs=2, device="cpu", seed=0,
                    policy_kwargs={"net_arch": [32, 32], "optimizer_kwargs": optimizer_kwargs})
        model.learn(total_timesteps=128)
        vec.close()
        params.append(torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
    assert not torch.equal(params[0], torch.zeros_like(params[0])) and torch.equal(params[0], params[1])


def test_training_without_the_distribution_checks_learns_the_same_numbers_and_restores_them():
    import torch
    from stable_baselines3 import PPO

    Distribution = torch.distributions.Distribution
    prior = Distribution._validate_args  # (another library may have turned the checks off before)
    params, seen = [], []
    try:
        Distribution.set_default_validate_args(True)
        for unchecked in (False, True):
            vec = coop_marl.vector_env("ring4", 1, "residual", seed=0)
            model = PPO("MlpPolicy", vec, n_steps=16, batch_size=32, n_epochs=2, device="cpu", seed=0,
                        policy_kwargs={"net_arch": [32, 32]})
            if unchecked:
                with tr.unchecked_distributions():
                    seen.append(torch.distributions.Normal(torch.zeros(1), torch.ones(1))._validate_args)
                    model.learn(total_timesteps=128)
            else:
                model.learn(total_timesteps=128)
            vec.close()
            params.append(torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach())
        assert seen == [False] and torch.distributions.Normal(torch.zeros(1), torch.ones(1))._validate_args  # restored
        assert torch.equal(params[0], params[1])
        with pytest.raises(ValueError):  # the checks are back: a negative scale is refused again
            torch.distributions.Normal(torch.zeros(1), -torch.ones(1))
        Distribution.set_default_validate_args(False)
        with tr.unchecked_distributions():
            pass
        assert not Distribution._validate_args  # what was there before is what comes back
    finally:
        Distribution.set_default_validate_args(prior)


def test_a_run_s_reward_takes_the_error_form_it_names():
    own = tr.RunSpec.make("residual_ppo_observer", ["ring4"], error_form="scenario")
    assert own.scenarios[0] == coop_marl.load_scenario("ring4")
    log = tr.RunSpec.make("residual_ppo_observer", ["ring4", "star6"], error_form="log", w_error=0.02)
    assert [(s.reward.error_form, s.reward.w_error) for s in log.scenarios] == [("log", 0.02), ("log", 0.02)]
    linear = tr.RunSpec.make("residual_ppo_observer", ["ring4"], error_form="linear", w_error=3.0)
    assert linear.scenarios[0].reward.error_form == "linear" and linear.scenarios[0].reward.w_error == 3.0


def _actor_and_critic(model):
    import torch

    vec = torch.nn.utils.parameters_to_vector
    actor = tr.actor_parameters(model.policy)
    ids = {id(p) for p in actor}
    critic = [p for p in model.policy.parameters() if id(p) not in ids]
    return vec(actor).detach().clone(), vec(critic).detach().clone()


@pytest.mark.parametrize("warmup, actor_moves", [(10**6, False), (128, True)])
def test_the_critic_warmup_holds_the_actor_where_it_started(tmp_path, warmup, actor_moves):
    from coop_marl.learning import algorithms

    kw = dict(total_steps=512, n_steps=32, batch_size=64, n_epochs=2, num_envs=1, learning_rate=0.01)
    import torch

    spec = tr.RunSpec.make("residual_ppo", ["ring4"], seed=3, critic_warmup=warmup, **kw)
    vec = coop_marl.vector_env("ring4", 1, "residual", seed=3)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as train() builds it: the orthogonal init's QR differs in the last bits on more threads
    try:
        fresh = algorithms.get("residual_ppo").build(vec, spec.params, 3, "cpu")
    finally:
        torch.set_num_threads(threads)
    tr.zero_last_layer(fresh)
    actor0, critic0 = _actor_and_critic(fresh)
    vec.close()
    run = tr.train(spec, tmp_path, progress=False)
    trained = algorithms.get("residual_ppo").load(run / "model.zip", None, "cpu")
    actor, critic = _actor_and_critic(trained)
    assert not bool((critic == critic0).all())  # the critic learned either way
    assert bool((actor == actor0).all()) != actor_moves
    assert all(p.requires_grad for p in tr.actor_parameters(trained.policy))  # saved free: resuming is training
    ckpt = checkpoint.read(run)
    assert bool(np.any(ckpt.tensors["action.weight"] != 0)) == actor_moves  # held: the residual is still zero, the QP


def test_mappo_trains_a_central_critic_and_its_checkpoint_acts_on_local_observations(tmp_path):
    import torch

    from coop_marl.errors import TransferWarning
    from coop_marl.learning import algorithms

    spec = tr.RunSpec.make("residual_mappo_observer", ["ring4", "star6"], seed=1, total_steps=384, n_steps=32, batch_size=64,
                           n_epochs=1, num_envs=2, workers=0, learning_rate=0.01)
    run = tr.train(spec, tmp_path, progress=False)
    model = algorithms.get("residual_mappo_observer").load(run / "model.zip", None, "cpu")
    ckpt = checkpoint.read(run)
    d = ckpt.observation_dim
    assert model.observation_space.shape == (3 * d,) and model.policy.mlp_extractor.value_net[0].in_features == 3 * d
    vec = coop_marl.vector_env("star6", 1, "residual", base="qp_observer", critic_state=True, seed=0)
    full = vec.reset()
    vec.close()
    local = full[:, :d]
    noise = np.random.default_rng(0).normal(size=(len(local), 2 * d)).astype(np.float32)
    for team in (full[:, d:], noise):
        with torch.no_grad():  # whatever the team columns hold, the actor's mean is the checkpoint's
            mean = model.policy.get_distribution(torch.as_tensor(np.hstack([local, team]))).distribution.mean.numpy()
        np.testing.assert_allclose(np.clip(mean, -1, 1), ckpt.actor()(local), rtol=1e-5, atol=1e-6)
    with torch.no_grad():  # and the critic reads them
        values = [model.policy.predict_values(torch.as_tensor(np.hstack([local, t]))).numpy() for t in (full[:, d:], noise)]
    assert not np.allclose(values[0], values[1])
    env = coop_marl.parallel_env("grid9", max_cycles=4)  # another graph: the actor needs only its own observation
    obs, _ = env.reset(seed=0)
    with pytest.warns(TransferWarning, match=r"acts on grid9-v0 outside its training envelope: 9 arms \(trained on 4–6\)"):
        policy = policies.make("residual_mappo_observer", env, path=str(run))
    assert sorted(policy(obs)) == sorted(env.agents)


def test_the_zoo_policies_know_their_envelope_and_an_unknown_one_is_said_so(tmp_path):
    import shutil

    from coop_marl.errors import TransferWarning
    from coop_marl.learning import zoo

    env = coop_marl.parallel_env("crossing4", max_cycles=3)
    robot_ok = [a for a, r in zoo.available() if r == "iiwa"]
    for algorithm in robot_ok:  # every iiwa zoo checkpoint: inside its envelope on a scenario it was trained on
        on = json.loads((zoo.find(algorithm, "iiwa") / "policy.json").read_text())["provenance"]["trained_on"]
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("error", TransferWarning)
            from coop_marl.learning.randomise import is_split, parse_split

            first = parse_split(on[0]).draw(0) if is_split(on[0]) else on[0]  # a train split's first draw
            policies.make(algorithm, coop_marl.parallel_env(first, max_cycles=3))
    folder = tmp_path / "renamed"
    shutil.copytree(zoo.find("residual_ppo", "iiwa"), folder)
    meta = json.loads((folder / "policy.json").read_text())
    meta["provenance"].pop("envelope", None)
    meta["provenance"]["trained_on"] = ["a_scenario_this_install_lacks"]
    (folder / "policy.json").write_text(json.dumps(meta))
    with pytest.warns(TransferWarning, match=r"its training envelope is unknown"):
        policies.make("residual_ppo", env, path=str(folder))


def test_the_envelope_names_a_channel_from_the_channel_or_its_events_not_only_from_tags():
    import dataclasses

    from coop_marl.learning.envelope import envelope_of
    from coop_marl.task.scenario import ChannelSpec

    ring4 = coop_marl.load_scenario("ring4")
    lossy = dataclasses.replace(ring4, channel=ChannelSpec(loss=0.2), tags=())  # a lossy channel, no event, no tag
    events = dataclasses.replace(coop_marl.load_scenario("faults8"), tags=())  # an ideal channel with delay and noise events
    assert envelope_of([ring4])["conditions"] == []
    assert envelope_of([lossy])["conditions"] == ["channel"]
    assert envelope_of([events])["conditions"] == ["channel", "faults"]


@pytest.mark.parametrize("script, argv, message", [
    ("residual_ppo.py", ["--total-steps", "0"], "residual_ppo.py: hyper-parameter overrides of residual_ppo: total_steps = 0; expected int >= 1"),
    ("ppo.py", ["--scenario", "nosuch"], "ppo.py: unknown scenario 'nosuch'"),
    ("rllib_ppo.py", ["--iterations", "0"], "rllib_ppo.py: error: --iterations 0: expected a whole number >= 1"),
    ("rllib_ppo.py", ["--scenario", "nosuch"], "rllib_ppo.py: error: --scenario: unknown scenario 'nosuch'"),
    ("rllib_ppo.py", ["--mode", "res"], "--mode 'res': expected 'residual' or 'scratch'"),
    ("rllib_ppo.py", ["--scale", "nan"], "--scale nan: expected the residual's reach"),
    ("rllib_ppo.py", ["--seed", "-1"], "--seed -1: expected a whole number >= 0"),
])
def test_a_baseline_script_s_bad_value_is_one_line_and_exit_2(tmp_path, script, argv, message):
    """Before, the SB3 scripts printed the error's traceback; the RLlib one passed anything to Ray's workers."""
    import subprocess
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "baselines" / script
    proc = subprocess.run([sys.executable, str(path), *argv, "--out", str(tmp_path / "runs")], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()  # (argparse's usage lines first for the RLlib script's)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and message in lines[-1], proc.stderr
    assert not (tmp_path / "runs").exists()


def test_a_run_summary_names_the_rounding_and_the_points_without_an_episode_only_where_they_are(tmp_path):
    cfg = {"hyperparams": {"total_steps": 256}, "agent_steps": 256, "rollout_agent_steps": 128, "train_seconds": 3.0,
           "agent_steps_per_second": 85.0, "learning_share": 0.5}
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    (tmp_path / "curve.csv").write_text("agent_steps,episodes,return_mean,seconds\n128,0,nan,1\n256,2,-3.5,2\n")
    line = tr.run_summary(tmp_path)
    assert line == f"{tmp_path}: 256 agent-steps, 3 s, 85 agent-steps/s (50% learning); 1 of 2 curve points have no finished training episode (return_mean nan)"
    (tmp_path / "curve.csv").write_text("agent_steps,episodes,return_mean,seconds\n128,1,-4,1\n256,2,-3.5,2\n")
    assert tr.run_summary(tmp_path).endswith("(50% learning)")


@pytest.mark.slow
def test_train_logs_to_tensorboard_with_sb3_s_logger_and_learns_the_same(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    args = ["train", "--scenarios", "ring4", "--algorithms", "ppo", "--steps", "256", *TINY]
    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    assert main([*args, "--out", str(tmp_path / "logged"), "--tensorboard", str(tmp_path / "tb")]) == 0
    logs = list((tmp_path / "tb" / "ppo_ring4_s0").glob("events.out.tfevents.*"))
    assert logs, list((tmp_path / "tb").rglob("*"))
    acc = EventAccumulator(str(logs[0].parent))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert {"train/value_loss", "train/policy_gradient_loss", "time/fps"} <= set(tags), tags
    steps = [e.step for e in acc.Scalars("train/value_loss")]
    assert steps and steps[-1] == 256 and all(x % 128 == 0 for x in steps)  # at agent-steps of whole rollouts
    a, b = (checkpoint.read(tmp_path / d / "ppo_ring4_s0") for d in ("plain", "logged"))
    assert all(np.array_equal(a.tensors[k], b.tensors[k]) for k in a.tensors)  # logging does not change what is learned


def _portable_folder(run, out):
    from coop_marl.argtypes import is_portable

    assert run.parent == out and run.is_dir() and (run / "config.json").is_file()
    assert is_portable(run.name) and len(run.name.encode()) <= tr.RUN_NAME_BYTES <= 255, run.name


# a drawn scenario decides the arm count, so the rollout buffer of the tiny budget need not divide by the batch
@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size:UserWarning")
def test_a_run_on_a_family_split_gets_a_folder_every_system_holds_and_an_old_one_is_resumed(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["train", "--scenarios", "channel:train@iiwa", "--algorithms", "ppo", "--steps", "1", "--out", str(out),
                 *TINY[:-1], "workers=0", "--no-progress"]) == 0
    (run,) = [p for p in out.iterdir() if p.is_dir()]
    _portable_folder(run, out)
    assert run.name == "ppo_channel-train@iiwa~4cd0d5703f_s0"  # as docs/learning.md shows it
    assert f"{run}: " in capsys.readouterr().out
    cfg = _config(run)
    assert cfg["scenario"] == "channel:train@iiwa" and cfg["trained_on"] == ["channel:train@iiwa"]  # the exact label
    # a run an earlier version wrote under the raw name is found there, not trained again beside it
    spec = tr.RunSpec.make("ppo", ["channel:train@iiwa"], total_steps=1, n_steps=32, batch_size=64, n_epochs=1,
                           save_every=256, num_envs=1, workers=0)
    assert spec.name == run.name and spec.legacy_name == "ppo_channel:train@iiwa_s0"
    legacy = run.rename(out / spec.legacy_name)
    assert tr.run_folder(out, spec) == legacy and tr.train(spec, out, progress=False) == legacy
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == [spec.legacy_name]
    (legacy / "config.json").unlink()  # no run there: the new name
    assert tr.run_folder(out, spec) == out / spec.name


# a drawn scenario decides the arm count, so the rollout buffer of the tiny budget need not divide by the batch
@pytest.mark.filterwarnings("ignore:You have specified a mini-batch size:UserWarning")
def test_a_mix_of_40_scenarios_trains_into_a_short_distinct_folder(tmp_path, monkeypatch):
    import dataclasses
    import itertools

    iiwa = (n for n in (f"channel:{k}" for k in itertools.count(1000)) if coop_marl.load_scenario(n).robot == "iiwa")
    names = list(itertools.islice(iiwa, 41))
    assert len("+".join(names[:40]).encode()) > 255  # the raw label alone passes a file name's limit
    # the curve's evaluation plays one episode per scenario (40 here): a stand-in keeps the test short
    monkeypatch.setattr(tr, "evaluate_episode", lambda *a, **k: {"team_return": 0.0, "final_error_mm": 1.0,
                                                                   "mean_error_mm": 1.0, "failed": ""})
    tiny = dict(total_steps=1, n_steps=32, batch_size=64, n_epochs=1, save_every=256, num_envs=1, workers=0)
    spec = tr.RunSpec.make("residual_mappo_observer", names[:40], **tiny)
    run = tr.train(spec, tmp_path, progress=False)
    _portable_folder(run, tmp_path)
    assert run.name == spec.name and run.name.startswith("residual_mappo_observer_channel-1000+channel-")
    assert _config(run)["trained_on"] == names[:40] and _config(run)["scenario"] == "+".join(names[:40])
    # mixes that share the first 100 bytes, and the seeds, get folders of their own
    others = [dataclasses.replace(tr.RunSpec.make("residual_mappo_observer", mix, **tiny), seed=seed)
              for mix in (names[:39], names[1:], names[:40][::-1]) for seed in (0, 1, 10)]
    others += [dataclasses.replace(spec, seed=seed) for seed in (0, 1, 10)]
    folders = {s.name for s in others}
    assert len(folders) == len(others) and spec.name in folders
    assert all(len(f.encode()) <= tr.RUN_NAME_BYTES for f in folders)


def test_the_progress_bar_counts_to_the_steps_a_run_trains_not_the_budget_as_given(tmp_path, monkeypatch):
    """SB3's bar counts to learn()'s total_timesteps: the budget rounded up to whole rollouts
    (--steps 2000 with rollouts of 8,192 agent-steps read 8,192/2,000)."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    asked, learn = [], OnPolicyAlgorithm.learn

    def spy(self, total_timesteps, *args, **kwargs):
        asked.append(total_timesteps)
        return learn(self, total_timesteps, *args, **kwargs)

    monkeypatch.setattr(OnPolicyAlgorithm, "learn", spy)
    spec = tr.RunSpec.make("residual_ppo", ["ring4"], seed=0, total_steps=300, n_steps=32, batch_size=64, n_epochs=1,
                           num_envs=1, save_every=10_000)
    run = tr.train(spec, tmp_path, progress=False)
    assert asked == [384] and _config(run)["agent_steps"] == 384  # 3 rollouts of 32 steps × 4 arms
    assert tr.whole_rollouts(2000, 8192) == 8192 and tr.whole_rollouts(8192, 8192) == 8192 and tr.whole_rollouts(8193, 8192) == 16384
