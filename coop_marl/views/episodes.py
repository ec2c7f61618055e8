"""Who is in each copy's episode: one book for every caller that steps a system
(``docs/environment.md``, "Episodes").

:class:`EpisodeBook` keeps, as arrays over the arms of K copies (a single env is K = 1), which
arms are live agents of their copy's episode, and turns a step's fired events, collisions and
clocks into who reported, who terminated, which copies ran out of time and who goes on. The
PettingZoo env, the vector engine and the board's copies read the same outcome.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["EpisodeBook", "StepOutcome"]


class StepOutcome(NamedTuple):
    """What a step did to the copies' episodes (N: every arm of every copy, K: copies)."""

    reported: np.ndarray  # (N,) bool: the arms the step reports: live before it, or joined at it
    joined: list[int]  # the arms that joined at this step, in the order their events fired
    terminated: np.ndarray | None  # (N,) bool: the arms whose life ends (they left, or collided where that ends it); None: none can
    out_of_time: np.ndarray  # (K,) bool: the copies whose episode is truncated at this step (max_cycles)
    over: list[int]  # the copies whose episode is over (out of time, or no live arm left)


class EpisodeBook:
    """The live agents of K copies' episodes, arms ``offsets[c]`` to ``offsets[c + 1]`` being copy c's."""

    def __init__(self, sizes: list[int], max_cycles, terminate_on_collision):
        self.sizes = list(sizes)
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(np.int64)
        self._moved(np.zeros(int(self.offsets[-1]), dtype=bool))
        self.rules(max_cycles, terminate_on_collision)

    def rules(self, max_cycles, terminate_on_collision) -> None:
        """Each copy's time limit [steps] and whether a collision ends an arm's life (K values each)."""
        self.max_cycles = np.asarray(max_cycles, dtype=np.int64).reshape(len(self.sizes))
        ends = np.repeat(np.asarray(terminate_on_collision, dtype=bool).reshape(len(self.sizes)), self.sizes)
        self.collision_ends = ends if ends.any() else None
        self._soonest = int(self.max_cycles.min())  # the first step at which some copy runs out of time
        self._quiet_outcome()

    def start(self, c: int, active: np.ndarray) -> None:
        """Copy c starts an episode with the arms ``active`` (its arms present from the start)."""
        live = self.live.copy()  # (a new array: an outcome handed out before holds the old one)
        live[self.offsets[c] : self.offsets[c + 1]] = active
        self._moved(live)

    def _moved(self, live: np.ndarray) -> None:
        self.live = live
        self._empty = np.flatnonzero(~np.logical_or.reduceat(live, self.offsets[:-1])).tolist() if len(live) else []
        if hasattr(self, "_soonest"):
            self._quiet_outcome()

    def _quiet_outcome(self) -> None:
        """The outcome of a step at which nothing fires, nothing can end a life and no copy runs out of time."""
        never = np.zeros(len(self.sizes), dtype=bool)
        never.flags.writeable = False
        self._quiet = StepOutcome(self.live, [], None, never, self._empty)

    def step(self, steps, fired: list, collision: np.ndarray) -> StepOutcome:
        """The outcome of a step after which copy c's clock reads ``steps[c]`` (a single copy's:
        a number), its events ``fired[c]`` fired (an arm that leaves ends its life, one that
        joins reports from now on) and ``collision`` (N,) holds each arm's contact; the book
        moves to the agents after it."""
        if self.collision_ends is None and not any(fired) and (steps if type(steps) is int else int(steps.max())) < self._soonest:
            return self._quiet  # the common step: the same agents go on
        reported, joined, left = self.live, [], []
        for c, events in enumerate(fired):
            if not events:
                continue
            lo = int(self.offsets[c])
            for ev in events:
                if ev.kind == "leave":
                    left.append(lo + ev.arm)
                elif ev.kind == "join":
                    joined.append(lo + ev.arm)
        if joined:
            reported = reported.copy()
            reported[joined] = True
        terminated = None
        if self.collision_ends is not None:
            terminated = collision & self.collision_ends
        if left:
            terminated = np.zeros(len(self.live), dtype=bool) if terminated is None else terminated
            terminated[left] = True
        out_of_time = np.greater_equal(steps, self.max_cycles)
        late = out_of_time.any()
        if terminated is None and not late and not joined:  # the common step: the same agents go on
            return StepOutcome(reported, joined, None, out_of_time, self._empty)
        live = reported if terminated is None else reported & ~terminated
        if late:
            live = live & ~np.repeat(out_of_time, self.sizes)
        self._moved(live)
        return StepOutcome(reported, joined, terminated, out_of_time, self._empty)
