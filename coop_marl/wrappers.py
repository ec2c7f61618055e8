"""PettingZoo ``ParallelEnv`` → ``ParallelEnv`` wrappers.

* :func:`black_death` — SuperSuit's ``black_death`` for vectorised training, as released in
  SuperSuit ≤ 3.11 with two gaps closed: an episode ends when every live agent is terminated
  *or* truncated (the release tests *and*, so a truncated episode never ends: SuperSuit issue
  #254, fixed upstream by PR #265), and agents absent at reset (arms that join later) get
  zero observations from the start, not only after they leave.
"""

from __future__ import annotations

import numpy as np

__all__ = ["black_death"]


def black_death(env):
    """Zero observations and rewards for arms not in the system, so every step has all agents.

    Use it before ``supersuit.pettingzoo_env_to_vec_env_v1`` for scenarios where arms leave
    or join (``faults8``). Requires ``supersuit`` (the ``rl`` extra).
    """
    from supersuit.multiagent_wrappers.black_death import black_death_par

    class _BlackDeath(black_death_par):
        def reset(self, seed=None, options=None):
            obs, infos = self.env.reset(seed=seed, options=options)
            self.agents = list(self.env.possible_agents)
            self._check_valid_for_black_death()
            pad = {a: np.zeros_like(self.observation_space(a).low) for a in self.agents if a not in obs}
            return {**obs, **pad}, {**{a: {} for a in pad}, **infos}

        def step(self, actions):
            live = {a: actions[a] for a in self.env.agents}
            obs, rewards, terms, truncs, infos = self.env.step(live)
            missing = [a for a in self.agents if a not in obs]
            done = bool(terms) and all(terms[a] or truncs[a] for a in terms)
            out_obs = {**{a: np.zeros_like(self.observation_space(a).low) for a in missing}, **obs}
            out_rew = {**{a: 0.0 for a in missing}, **rewards}
            out_info = {**{a: {} for a in missing}, **infos}
            dones = dict.fromkeys(self.agents, done)
            if done:
                self.agents = []
            return out_obs, out_rew, dones, dones, out_info

    return _BlackDeath(env)
