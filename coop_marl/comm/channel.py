"""The message channel between graph neighbours, one env step at a time.

Every step each arm i sends one message m_i = (δ_i, r̂_i, v̂_i, â_i): its estimate of the
reference point and its reference observer's estimate (:mod:`coop_marl.control.observer`), 12
numbers in [m], [m], [m/s], [m/s²]. Its neighbours receive, for the whole step,

    m̃_i(t) = m_i(t − d) + n,    n ~ N(0, σ² I)

with the delay d [steps] and noise σ (in each field's own unit) that the scenario's events set
(:class:`~coop_marl.task.events.EventSchedule`; both 0 by default: the ideal channel). Before d
steps have passed, the oldest message stands in. Which arms hear whom is the graph in force
(:class:`~coop_marl.views.records.NeighbourTables`); the channel decides what they hear.
"""

from __future__ import annotations

import numpy as np

from ..control import observer

__all__ = ["Channel"]


class Channel:
    """The messages of one env: the history a delay needs, and the observer update fed by it.

    ``max_delay`` [steps]: the longest delay any event of the scenario sets (the history kept).
    """

    def __init__(self, max_delay: int):
        self._keep = max_delay + 1
        #: the messages sent at the last ``max_delay + 1`` steps, oldest first ((N, 12) each)
        self.history: list[np.ndarray] = []

    def reset(self) -> None:
        self.history = []

    def estimates(self, mode: str, prev, tables, gain: float, dt: float, informed: np.ndarray, active: np.ndarray,
                  delta: np.ndarray, r_d: np.ndarray, v_d: np.ndarray) -> np.ndarray:
        """(N, 3, 3) reference estimates (r̂, v̂, â) of every arm after this step: ``"reset"`` starts
        them afresh (informed arms at the truth), ``"step"`` advances them one period from what
        each arm received in the previous snapshot ``prev``, ``"hold"`` keeps ``prev``'s."""
        if mode == "hold":
            return prev.estimate
        if mode == "reset":
            est = observer.initial_estimate(delta)
            est[informed] = np.stack([r_d, v_d, np.zeros(3)])
            return est
        return observer.advance(prev.estimate, prev.received_estimate, tables.slots, tables.slot_mask, gain, dt, informed,
                                active, delta, r_d, v_d, (v_d - prev.reference_velocity) / dt)

    def transmit(self, sent: np.ndarray, delay: int, sigma: float, rng: np.random.Generator) -> np.ndarray:
        """What neighbours receive of this step's messages ``sent`` (N, 12): ``delay`` steps old,
        plus noise of ``sigma``. With no delay event in the scenario nothing is kept."""
        if self._keep == 1:
            received = sent
        else:
            self.history.append(sent)
            if len(self.history) > self._keep:
                del self.history[: len(self.history) - self._keep]
            received = self.history[max(0, len(self.history) - 1 - delay)]
        if sigma > 0:
            received = received + rng.normal(0.0, sigma, received.shape)
        return received
