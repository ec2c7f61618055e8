"""The model zoo: bundled data-only checkpoints loaded by name, for every bundled scenario."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.errors import TransferWarning
from coop_marl.learning import zoo
from coop_marl.learning.algorithms import ALGORITHMS
from coop_marl.learning.algorithms.base import INERT
from coop_marl.learning.randomise import is_split, parse_split
from coop_marl.learning.train import RESUMABLE, hyperparameters, training_scenario
from coop_marl.sim.robots import ROBOTS
from coop_marl.task.scenario import list_scenarios

ZOO = sorted(zoo.available())


def test_the_zoo_holds_registered_algorithms_for_registered_robots_and_stays_small():
    assert ZOO, "the bundled zoo is empty"
    assert all(a in ALGORITHMS and r in ROBOTS for a, r in ZOO), ZOO
    size = sum(f.stat().st_size for f in zoo.ZOO_DIR.rglob("*") if f.is_file())
    assert size < 4e6, f"the zoo is {size / 1e6:.1f} MB"


@pytest.mark.parametrize("algorithm, robot", ZOO)
def test_each_zoo_checkpoint_says_what_it_was_trained_on(algorithm, robot):
    meta = json.loads((zoo.find(algorithm, robot) / "policy.json").read_text())
    prov = meta["provenance"]
    mode, base = ALGORITHMS[algorithm].mode, ALGORITHMS[algorithm].base
    assert meta["robot"] == robot and meta["mode"] == mode and meta["base"] == base and prov["algorithm"] == algorithm
    # trained on today's scenario content with the values today's hyper-parameter file gives its
    # run (else: retrain, see zoo/README.md)
    version, params = hyperparameters(algorithm, prov["scenario"])
    # the scenarios with the run's reward (its error form, when the file sets one)
    # (a family's train split: the family file's content, the robot and the reward's keys)
    trained = [parse_split(s) if is_split(s) else coop_marl.load_scenario(s) for s in prov["trained_on"]]
    assert prov["scenario_digests"] == [training_scenario(s, params).digest() for s in trained]
    shaping = lambda hp: {k: v for k, v in hp.items() if k not in RESUMABLE}  # workers, save_every: speed and bookkeeping only
    recorded = {**INERT, **prov["hyperparams"]}  # a key added since it was trained: its value before the key existed
    assert shaping(recorded) == shaping(params) and prov["hyperparams_version"] <= version
    assert prov["agent_steps"] >= params["total_steps"]


@pytest.mark.parametrize("scenario", list_scenarios())
def test_the_zoo_loads_by_name_and_acts_safely_on_every_bundled_scenario(scenario):
    env = coop_marl.parallel_env(scenario, max_cycles=3)
    obs, _ = env.reset(seed=0)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always", TransferWarning)
        made = {a: policies.make(a, env) for a, r in ZOO if r == env.robot.name}
    # a policy off its training envelope (100 arms, obstacles, dynamic physics, ...) says so, once, naming each gap
    warned = [str(w.message) for w in said if issubclass(w.category, TransferWarning)]
    outside = {name: p.transfer for name, p in made.items() if p.transfer}
    assert len(warned) == len(outside), (warned, outside)
    assert all(any(f"{name}-{env.robot.name}'" in m and all(g in m for g in gaps) for m in warned) for name, gaps in outside.items())
    for name, policy in made.items():
        assert policy.config["robot"] == env.robot.name, name
        acts = policy(obs)
        assert sorted(acts) == sorted(env.agents)
        vmax = env.robot.velocity_array
        assert all(np.all(np.abs(u) <= vmax + 1e-9) for u in acts.values()), name
    obs, _, _, _, infos = env.step(made["residual_ppo"](obs))
    assert not any(i["joint_limit_violation"] or i["velocity_limit_violation"] for i in infos.values())


def test_a_robot_without_a_bundled_policy_names_the_fix():
    with pytest.raises(policies.PolicyError, match=r"no 'ppo' policy for the ur5; bundled: .*coop-marl train --algorithms ppo"):
        zoo.find("ppo", "ur5")


def test_a_checkpoint_on_the_wrong_base_names_the_right_policy():
    env = coop_marl.parallel_env("ring4", max_cycles=2)
    with pytest.raises(policies.PolicyError, match=r"is a residual on 'qp_observer', not on 'qp'; evaluate it as residual_ppo_observer="):
        policies.make("residual_ppo", env, path=zoo.find("residual_ppo_observer", "iiwa"))
