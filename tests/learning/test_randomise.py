"""Domain randomisation over a family's train split: each copy drawn anew at every reset, robot
and arm count held, deterministic for a seed, trained through the real SB3 loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

import coop_marl
from coop_marl.errors import CoopMarlError
from coop_marl.learning.randomise import TrainSplit, expand_split, parse_split
from coop_marl.task.family import load_family


def _roll(vec, steps: int):
    names, obs_seen, dones = [], [], 0
    obs = vec.reset()
    obs_seen.append(obs.copy())
    zeros = np.zeros((vec.num_envs, vec.action_space.shape[0]), dtype=np.float32)
    for _ in range(steps):
        obs, _, done, infos = vec.step(zeros)
        obs_seen.append(obs.copy())
        dones += int(done.sum())
        if done.any():
            assert all("terminal_observation" in infos[k] for k in np.flatnonzero(done))
        names.append(tuple(s.name for s in vec.copy_scenarios()))
    return names, np.array(obs_seen), dones


def test_each_copy_draws_a_new_scenario_at_every_reset_with_its_robot_and_arm_count_held():
    vec = coop_marl.vector_env("channel:train@iiwa", num_envs=3, mode="residual", base="qp_observer", seed=4, max_cycles=12)
    sizes = list(vec.sizes)
    names, obs, dones = _roll(vec, 37)
    assert dones == 3 * sum(sizes)  # three episodes of 12 steps: every arm done at each end
    episodes = sorted(set(names))
    assert len(episodes) == 4  # the first draws, then one more at each of 3 resets
    fam = load_family("channel")
    for c in range(3):
        seen = [n[c] for n in names[::12]]
        assert len(set(seen)) == len(seen)  # a new draw each episode
        scen = vec.copy_scenarios()[c]
        assert scen.robot == "iiwa" and scen.num_arms == sizes[c]
        assert all(int(n.split(":")[1].split("[")[0]) >= fam.train_from for n in seen)  # never a test seed
    assert obs.shape[1] == sum(sizes)
    again = coop_marl.vector_env("channel:train@iiwa", num_envs=3, mode="residual", base="qp_observer", seed=4, max_cycles=12)
    names2, obs2, _ = _roll(again, 37)
    assert names2 == names and np.array_equal(obs2, obs)  # a seeded run replays
    other = coop_marl.vector_env("channel:train@iiwa", num_envs=3, mode="residual", base="qp_observer", seed=5, max_cycles=12)
    _, obs3, _ = _roll(other, 13)
    assert not np.array_equal(obs3, obs[:14])  # another seed: other resets of the same draws


def test_a_split_s_draw_holds_the_robot_and_arm_count_and_keeps_the_other_laws():
    split = TrainSplit("channel", "panda")
    first = split.draw(2)
    later = [split.draw(2, k, first.num_arms) for k in range(1, 8)]
    assert {s.robot for s in [first, *later]} == {"panda"} and {s.num_arms for s in later} == {first.num_arms}
    assert len({(s.topology.kind, s.channel.delay, s.reference.kind) for s in later}) > 3
    assert 0.3 * first.num_arms <= later[0].layout.radius <= 0.42 * first.num_arms  # per_arm with the held count


def test_a_split_is_named_per_robot_and_a_robot_the_family_cannot_draw_is_refused():
    assert [s.name for s in expand_split("channel:train")] == ["channel:train@iiwa", "channel:train@panda"]
    assert parse_split("faults:train@panda").robot == "panda"
    with pytest.raises(CoopMarlError, match=r"family 'channel' draws \['iiwa', 'panda'\]; a vector env has one robot: name it"):
        parse_split("channel:train")
    with pytest.raises(CoopMarlError, match=r"draws \['iiwa', 'panda'\], not 'ur5'"):
        parse_split("channel:train@ur5")


def test_training_on_a_split_records_it_and_its_draws_envelope(tmp_path):
    from coop_marl.learning.train import RunSpec, train

    spec = RunSpec.make("residual_ppo_observer", ["faults:train@iiwa"], total_steps=200, n_steps=16, batch_size=32, n_epochs=1,
                        num_envs=2)
    run = train(spec, tmp_path, progress=False)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["trained_on"] == ["faults:train@iiwa"] and cfg["agent_steps"] >= 200
    split = TrainSplit("faults", "iiwa")
    arms = sorted({split.draw(c).num_arms for c in range(2)})
    assert cfg["envelope"]["num_arms"] == [arms[0], arms[-1]]
    assert "faults" in cfg["envelope"]["conditions"] or "channel" in cfg["envelope"]["conditions"]
    assert cfg["scenario_digests"] == [spec.scenarios[0].digest()] and isinstance(spec.scenarios[0], TrainSplit)
    # evaluated like any checkpoint, on a test draw of its family
    import warnings

    from coop_marl import policies
    from coop_marl.errors import TransferWarning

    env = coop_marl.parallel_env("faults:3", max_cycles=5)
    if env.unwrapped.robot.name == "iiwa":
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always", TransferWarning)
            pol = policies.make("residual_ppo_observer", env, path=str(run))
        warned = [str(w.message) for w in said if issubclass(w.category, TransferWarning)]
        # a test draw outside the envelope of the copies' first draws is said so, once, naming each gap
        assert len(warned) == bool(pol.transfer) and all(gap in warned[0] for gap in pol.transfer)
        obs, _ = env.reset(seed=0)
        env.step(pol(obs))


def test_train_refuses_a_mix_of_a_split_and_fixed_scenarios_by_name(tmp_path, capsys):
    from coop_marl.cli import main

    code = main(["train", "--scenarios", "channel:train", "ring4", "--mix", "--out", str(tmp_path / "o"), "--steps", "10"])
    err = capsys.readouterr().err
    assert code == 2 and "--mix of a family's train split (channel:train@iiwa, channel:train@panda) and fixed scenarios (ring4)" in err
    assert not (tmp_path / "o").exists()
