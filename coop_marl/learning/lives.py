"""Each sub-env's life as SB3 sees it, for the two engines of the vector env
(:class:`~coop_marl.learning.vector._Copies`, :class:`~coop_marl.learning.batched.BatchedCopies`).

An arm's life in its copy's episode is one SB3 episode (``docs/learning.md``): its return and
length so far, SB3's Monitor record ``info["episode"]`` when it ends, the all-zero terminal
observation of a dead stretch, and with ``critic_state`` the team state appended to its rows.
"""

from __future__ import annotations

import time

import numpy as np
from gymnasium import spaces

__all__ = ["CopyLives"]


class CopyLives:
    """The lives of the arms of K copies, sub-env ``offsets[c] + i`` being arm i of copy c."""

    def start_lives(self, obs_space: spaces.Box, sizes: list[int], critic_state: bool, lists: bool = False) -> None:
        """Set up for copies of ``sizes`` arms whose actor sees ``obs_space`` (``lists``: keep the
        returns and lengths as Python lists, which a per-arm scalar update reads fastest)."""
        self.obs_space = obs_space
        self.actor_dim = int(obs_space.shape[0])
        self.critic_state = bool(critic_state)
        if self.critic_state:  # the arm's own observation, then the team's mean and maximum of it
            self.out_space = spaces.Box(-np.inf, np.inf, (3 * self.actor_dim,), np.float32)
        else:
            self.out_space = obs_space
        self.sizes = list(sizes)
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(int)
        self.total = int(self.offsets[-1])
        self._dead = np.zeros(self.out_space.shape, dtype=np.float32)  # a dead stretch's terminal observation
        self.alive = np.zeros(self.total, dtype=bool)  # the sub-env's arm in its life (SB3's episode)
        if lists:
            self._return, self._length = [0.0] * self.total, [0] * self.total
        else:
            self._return, self._length = np.zeros(self.total), np.zeros(self.total, dtype=np.int64)
        self._t0 = time.perf_counter()

    def team(self, c: int, obs: np.ndarray) -> np.ndarray:
        """Copy c's team state from its sub-envs' observations ``obs`` (base width): the mean and
        the maximum over its live arms of every feature (zeros when none is live)."""
        lo, hi = self.offsets[c], self.offsets[c + 1]
        live = self.alive[lo:hi]
        if not live.any():
            return np.zeros(2 * self.actor_dim, dtype=np.float32)
        rows = obs[lo:hi][live]
        return np.concatenate([rows.mean(axis=0), rows.max(axis=0)]).astype(np.float32)

    def _with_team(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` with every copy's team state appended to its arms' rows (``critic_state``;
        a dead sub-env's row stays all zeros)."""
        if not self.critic_state:
            return obs
        out = np.zeros((self.total, *self.out_space.shape), dtype=np.float32)
        out[:, : self.actor_dim] = obs
        for c in range(len(self.sizes)):
            lo, hi = self.offsets[c], self.offsets[c + 1]
            out[lo:hi, self.actor_dim :][self.alive[lo:hi]] = self.team(c, obs)
        return out

    def _end_life(self, k: int, info: dict) -> None:
        """Sub-env k's life ends: its Monitor record into ``info``, its return and length back to 0."""
        info["episode"] = {"r": float(self._return[k]), "l": int(self._length[k]),
                           "t": round(time.perf_counter() - self._t0, 6)}
        self._return[k], self._length[k] = 0.0, 0
