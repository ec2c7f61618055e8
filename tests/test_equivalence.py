"""The public equivalence checker (coop_marl.equivalence): it passes paths that give the same
transitions, over events, arms that leave and join, a price on messages and a team reward, and
names the first number that differs where a path is wrong."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import coop_marl
from coop_marl import equivalence
from coop_marl.errors import EquivalenceError

#: arms that leave and join early, links that drop, noise: every part of the episode's life
EARLY = [{"kind": "link_down", "step": 3, "edge": [2, 3]}, {"kind": "leave", "step": 4, "arm": 5},
         {"kind": "noise", "step": 5, "sigma": 0.0002}, {"kind": "join", "step": 8, "arm": 7},
         {"kind": "link_up", "step": 10, "edge": [2, 3]}]
#: every reward mode: the team's mean with a price on each message
PRICED_TEAM = {"mode": "team", "message_cost": 0.01}


class Nudged:
    """A ParallelEnv wrapper that is wrong in one number: ``agent``'s ``what`` at step ``at``."""

    def __init__(self, env, at: int, agent: str, what: str):
        self.env, self.at, self.agent, self.what, self.t = env, at, agent, what, 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None, options=None):
        self.t = 0
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        self.t += 1
        if self.t == self.at and self.agent in rewards:
            if self.what == "reward":
                rewards[self.agent] = np.nextafter(rewards[self.agent], np.inf)
            elif self.what == "observation":
                obs[self.agent] = obs[self.agent].copy()
                obs[self.agent][0] += 1e-6
            else:
                del infos[self.agent][self.what]
        return obs, rewards, terminated, truncated, infos


def _faults(**kw):
    return coop_marl.parallel_env("faults8", events=EARLY, max_cycles=14, reward=PRICED_TEAM, **kw)


def test_a_rebuilt_env_and_pettingzoo_s_round_trip_give_the_env_s_episodes():
    """The pickled env (a fresh world from its scenario) and PettingZoo's AEC round trip give the
    same episodes, through leaves, joins, a team reward and a price on messages."""
    from pettingzoo.utils.conversions import aec_to_parallel, parallel_to_aec

    assert equivalence.check_parallel(_faults, lambda: pickle.loads(pickle.dumps(_faults())), seeds=[0, 1]) == 28
    assert equivalence.check_parallel(_faults, lambda: aec_to_parallel(parallel_to_aec(_faults())), seeds=[2]) == 14


@pytest.mark.parametrize("what, said", [("reward", "seed 1, step 6, arm_2: the rewards differ"),
                                        ("observation", "seed 1, step 6, arm_2: the observations differ"),
                                        ("cost", "seed 1, step 6, arm_2: the info keys differ: ['cost'] only in the first")])
def test_the_checker_names_the_first_number_that_differs(what, said):
    with pytest.raises(EquivalenceError, match=said.replace("[", r"\[").replace("]", r"\]")):
        equivalence.check_parallel(_faults, lambda: Nudged(_faults(), 6, "arm_2", what), seeds=[1])


def test_the_checker_sees_a_difference_in_the_agents_after_a_step():
    class Early(Nudged):  # ends one agent's episode a step early, as a wrong book would
        def step(self, actions):
            out = self.env.step(actions)
            self.t += 1
            if self.t == 3:
                out[2]["arm_1"] = True
            return out

    with pytest.raises(EquivalenceError, match="step 3, arm_1: the terminations differ"):
        equivalence.check_parallel(_faults, lambda: Early(_faults(), 0, "", ""), seeds=[0])


@pytest.mark.parametrize("scenario, kw", [
    ("faults8", {"events": EARLY, "max_cycles": 12, "reward": PRICED_TEAM}),  # leaves, joins, the pooled reward
    ("ring4", {"max_cycles": 7, "reward": {"message_cost": 0.02}, "send": True}),  # a price on the messages an arm decides
])
def test_the_vector_engine_gives_the_per_copy_envs_transitions_on_every_reward_mode(scenario, kw):
    def make(engine):
        return lambda: coop_marl.vector_env(scenario, 3, "residual", seed=5, engine=engine, **dict(kw))

    assert equivalence.check_vector(make("copies"), make("system"), steps=26) > 0  # some lives ended and copies reset


def test_the_vector_checker_names_a_reward_that_differs():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Off(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            return obs, rewards * np.float32(1.0 + 1e-6), dones, infos

    def make():
        return coop_marl.vector_env("ring4", 2, "residual", seed=1, max_cycles=5)

    with pytest.raises(EquivalenceError, match="step 1: the rewards differ"):
        equivalence.check_vector(make, lambda: Off(make()), steps=3)


@pytest.mark.parametrize("seeds", [5, [], [-1], [0.5]])
def test_the_checker_refuses_seeds_it_cannot_replay_by_name(seeds):
    with pytest.raises(EquivalenceError, match=r"seeds = .*expected .*whole numbers >= 0"):
        equivalence.check_parallel(_faults, _faults, seeds=seeds)
    with pytest.raises(EquivalenceError, match=r"steps = 0; expected a whole number >= 1"):
        equivalence.check_vector(_faults, _faults, steps=0)
