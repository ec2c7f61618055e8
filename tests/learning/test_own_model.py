"""A user's own SB3 model, trained on the package's vector env, evaluated through the package:
``save_policy`` → ``policies.make``, the leaderboard's NAME=PATH, the data-only format; and a bare
``model.zip`` converted with the settings given on the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.cli import main
from coop_marl.learning import checkpoint
from coop_marl.learning.learned import save_policy

pytest.importorskip("stable_baselines3")


@pytest.fixture(scope="module")
def trained():
    from stable_baselines3 import PPO

    vec = coop_marl.vector_env("ring4", num_envs=1, mode="residual", base="qp_observer", scale=0.3, space="null", seed=0)
    model = PPO("MlpPolicy", vec, n_steps=32, batch_size=64, n_epochs=1, seed=0, policy_kwargs={"net_arch": [16]})
    model.learn(128)
    yield model, vec
    vec.close()


def test_an_sb3_model_saved_from_its_vector_env_acts_as_it_did_in_training(trained, tmp_path):
    model, vec = trained
    folder = save_policy(model, vec, tmp_path / "mine")
    meta = json.loads((folder / "policy.json").read_text())
    assert (meta["mode"], meta["base"], meta["scale"], meta["residual_space"]) == ("residual", "qp_observer", 0.3, "null")
    assert meta["provenance"]["trained_on"] == ["ring4"] and meta["provenance"]["algorithm"] == "residual_ppo_observer"
    assert meta["provenance"]["agent_steps"] == 128 and checkpoint.read(folder).meta == meta  # the data-only format

    env = coop_marl.parallel_env("ring4", max_cycles=5)
    policy = policies.make("residual_ppo_observer", env, path=folder)
    obs, _ = env.reset(seed=0)
    policy.reset(seed=0)
    ext = policy.adapter.augment(obs)
    batch = np.stack([ext[a] for a in env.agents])
    np.testing.assert_allclose(policy._predict(batch), model.predict(batch, deterministic=True)[0], atol=1e-6)
    acts = policy(obs)
    assert sorted(acts) == sorted(env.agents)
    with pytest.raises(policies.PolicyError, match=r"a residual on 'qp_observer', not on 'qp'; evaluate it as residual_ppo_observer="):
        policies.make("residual_ppo", env, path=folder)

    out = tmp_path / "board"
    assert main(["leaderboard", "--scenarios", "ring4", "--policies", f"residual_ppo_observer={folder}", "zero", "--seeds", "0",
                 "--max-cycles", "5", "--no-progress", "--out", str(out)]) == 0
    rows = {r["policy"] for r in json.loads((out / "results.json").read_text())["records"]}
    assert rows == {"residual_ppo_observer", "zero"}


def test_a_vector_env_with_the_team_state_or_without_the_projection_has_no_such_checkpoint(tmp_path):
    from stable_baselines3 import PPO

    from coop_marl.errors import CoopMarlError

    for kw, message in (({"mode": "residual", "critic_state": True}, "critic_state=True"), ({"mode": "raw"}, "mode 'raw' has no")):
        vec = coop_marl.vector_env("ring4", num_envs=1, **kw)
        model = PPO("MlpPolicy", vec, n_steps=8, batch_size=8, seed=0)
        with pytest.raises(CoopMarlError, match=message):
            save_policy(model, vec, tmp_path / "x")
        vec.close()
    assert not (tmp_path / "x" / "policy.json").exists()


def test_a_bare_model_zip_converts_with_its_settings_named(trained, tmp_path, capsys):
    model, vec = trained
    model.save(tmp_path / "bare.zip")  # no config.json beside it: SB3's own save
    env = coop_marl.parallel_env("ring4", max_cycles=3)
    with pytest.raises(coop_marl.errors.CoopMarlError, match=r"save the model with coop_marl.learning.learned.save_policy\(model, "
                                                              r"vec, FOLDER\), or convert it: coop-marl checkpoint convert"):
        policies.make("residual_ppo_observer", env, path=tmp_path / "bare.zip", trust=True)
    assert main(["checkpoint", "convert", str(tmp_path / "bare.zip"), "--out", str(tmp_path / "c")]) == 2
    assert "give the settings it trained with: --scenario NAME --mode residual|scratch" in capsys.readouterr().err
    assert main(["checkpoint", "convert", str(tmp_path / "bare.zip"), "--out", str(tmp_path / "c"), "--scenario", "ring4",
                 "--mode", "residual", "--base", "qp_observer", "--scale", "0.3", "--space", "null"]) == 0
    direct = save_policy(model, vec, tmp_path / "d")
    a, b = checkpoint.read(tmp_path / "c"), checkpoint.read(direct)
    assert {k: a.meta[k] for k in ("mode", "base", "scale", "residual_space", "robot", "neighbor_slots")} == \
           {k: b.meta[k] for k in ("mode", "base", "scale", "residual_space", "robot", "neighbor_slots")}
    assert all(np.array_equal(a.tensors[k], b.tensors[k]) for k in b.tensors)
