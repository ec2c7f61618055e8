"""The records an arm's knowledge and the env's state travel in (world frame, SI units).

:class:`LocalView` is what one arm may know at one step, :class:`ObstaclePoint` one pair of
its local sensing; :class:`Snapshot` is everything the env computes once per step;
:class:`NeighbourTables` the communication state that events change; :class:`EnvState` a
saved episode.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..sim.kinematics import KinematicState
from ..sim.world import Proximity
from ..specs import GainSpec

__all__ = ["EnvState", "LocalView", "NeighbourTables", "ObstaclePoint", "Snapshot"]


@dataclass(frozen=True, eq=False)
class ObstaclePoint:
    """One closest-point pair between a link of this arm and something else (world frame).

    ``distance`` [m]; ``normal`` unit vector from the other body to the arm point; ``jacobian``
    (3×m) of the arm point; ``velocity`` [m/s] of the other body's point; ``other`` its name.
    """

    distance: float
    normal: np.ndarray
    jacobian: np.ndarray
    velocity: np.ndarray
    point: np.ndarray
    other: str


@dataclass(frozen=True, eq=False)
class LocalView:
    """What arm i may know: its own state, its neighbours' messages, its local sensing.

    World frame; [m], [rad], [rad/s], [s]. ``reference`` and ``reference_velocity`` are None
    unless the arm is informed (ρ_i = 1). ``reference_estimate`` is the arm's own observer
    estimate (3×3, rows r̂_i [m], v̂_i [m/s], â_i [m/s²]; :mod:`coop_marl.comm.observer`) and
    ``neighbor_estimates`` its neighbours' as received, beside their ``neighbor_deltas``;
    ``neighbor_ages`` how many steps ago each of those messages was sent (``docs/network.md``).
    Nothing here comes from a non-neighbour. The arrays are read-only views of the step's
    state: copy them before changing them.
    """

    agent: str
    q: np.ndarray
    dq: np.ndarray
    ee_position: np.ndarray
    offset: np.ndarray
    delta: np.ndarray
    jacobian: np.ndarray
    manipulability: float
    manipulability_gradient: np.ndarray
    neighbor_deltas: Mapping[str, np.ndarray]
    reference_estimate: np.ndarray
    neighbor_estimates: Mapping[str, np.ndarray]
    neighbor_ages: Mapping[str, int]
    rho: int
    reference: np.ndarray | None
    reference_velocity: np.ndarray | None
    joint_limits: tuple[np.ndarray, np.ndarray]
    velocity_limits: np.ndarray
    obstacle_points: tuple[ObstaclePoint, ...]
    dt: float
    gains: GainSpec
    feedforward: bool
    #: terms already built from this view (the QP's box and obstacle rows, which the residual
    #: projection of the same step needs again): see :func:`coop_marl.control.terms.base.memoised`.
    #: Not an init field: a view made with ``dataclasses.replace`` starts with an empty memo.
    memo: dict = field(default_factory=dict, repr=False, init=False, compare=False)


@dataclass(frozen=True, eq=False)
class EnvState:
    """A saved episode state (see :meth:`CoopArmsEnv.save_state`)."""

    bullet: int
    q: np.ndarray
    dq: np.ndarray
    command: np.ndarray
    t: float
    steps: int
    agents: tuple[str, ...]
    schedule: tuple
    sent: tuple
    rng: dict
    snapshot: Snapshot
    fired: tuple
    annotations: dict


@dataclass(slots=True, eq=False)
class Snapshot:
    """Everything computed once per step (true state and what the agents measure)."""

    t: float
    true: KinematicState
    measured: KinematicState
    delta: np.ndarray  # (N, 3) true δ_i = r_i − r_i^rp
    measured_delta: np.ndarray  # (N, 3) δ_i from measured joint angles (what is sent)
    received: np.ndarray  # (N, 3) δ_j as an all-to-all listener receives it (the delay and noise events applied)
    reference: np.ndarray  # (3,)
    reference_velocity: np.ndarray  # (3,)
    tracking_error: np.ndarray  # (N,) ‖δ_i − r_d‖ [m]
    proximity: Proximity
    min_distance: np.ndarray  # (N,)
    estimate: np.ndarray  # (N, 3, 3) each arm's reference estimate, rows r̂ [m], v̂ [m/s], â [m/s²]
    received_estimate: np.ndarray  # (N, 3, 3) the estimates as an all-to-all listener receives them
    rows: np.ndarray  # (R, 12) the messages the arms hold (δ_j, r̂_j, v̂_j, â_j): one per sender on the ideal channel, one per link (and a zero row) on the others
    row_of: np.ndarray  # (N, D) int: the row of `rows` each neighbour slot holds
    row_ages: np.ndarray | None  # (R,) int: each row's age [steps]; None: every row is this step's (the ideal channel)
    age: np.ndarray  # (N, D) int: the age of what each neighbour slot holds [steps]
    sent: np.ndarray  # (N,) bool: who sent this step
    link_messages: np.ndarray  # (N,) int: the copies of this step's message each arm's live links carried
    delta_rate: np.ndarray | None  # (N, 3) δ̇_i over the last period [m/s] (for an event-triggered rule; else None)
    relay: Any = None  # the relay's state (coop_marl.comm.channel.Relay) when the protocol relays on a channel that can make messages late
    message_bytes: int = 100  # bytes of one message on a link this step (100; with the relay's columns 200)
    collided: np.ndarray | None = None  # (N,) int: the messages that collided at each arm this step (None: none could, no capacity limit)

    @property
    def heard(self) -> np.ndarray:
        """(N, D, 12) what each arm holds per neighbour slot (unused slots hold no message)."""
        return self.rows[self.row_of]


@dataclass(frozen=True, eq=False)
class NeighbourTables:
    """The communication state in force (events change it), in the forms the step needs.

    ``rho`` the informed flags (N,), ``neighbors`` each arm's current neighbours;
    ``slots``/``slot_mask`` (N, D) neighbour j of each observation slot and whether it is used;
    ``rho_col`` = ρ as a float column and ``inv_weight`` = 1 / (Σ_j A_ij + ρ_i) as a column: the
    constants of eq. (1). Nothing here is N×N: the weight matrix A (A_ii = 1) and ``A_off`` =
    A − I are made from the neighbours when asked for (:attr:`A`).
    """

    rho: np.ndarray
    neighbors: tuple[tuple[int, ...], ...]
    slots: np.ndarray
    slot_mask: np.ndarray
    rho_col: np.ndarray
    inv_weight: np.ndarray

    @classmethod
    def build(cls, neighbors, rho: np.ndarray, num_slots: int) -> NeighbourTables:
        """From every arm's current neighbours (sorted tuples) and ρ; a dense weight matrix A
        (N×N, A_ii = 1) is taken too and read by rows."""
        if isinstance(neighbors, np.ndarray):
            neighbors = [tuple(int(j) for j in np.flatnonzero(row) if j != i) for i, row in enumerate(neighbors)]
        n = len(neighbors)
        slots = np.zeros((n, num_slots), dtype=int)
        mask = np.zeros((n, num_slots), dtype=bool)
        degree = np.zeros(n)
        for i, nb in enumerate(neighbors):
            slots[i, : len(nb)] = nb
            mask[i, : len(nb)] = True
            degree[i] = len(nb)
        return cls(
            rho=rho, neighbors=tuple(tuple(nb) for nb in neighbors), slots=slots, slot_mask=mask,
            rho_col=rho[:, None].astype(float), inv_weight=1.0 / (1.0 + degree + rho)[:, None],
        )

    @property
    def A(self) -> np.ndarray:
        """The weight matrix in force (N×N, A_ii = 1, 1 between current neighbours), made when asked."""
        n = len(self.neighbors)
        A = np.eye(n)
        for i, nb in enumerate(self.neighbors):
            A[i, list(nb)] = 1.0
        return A

    @property
    def A_off(self) -> np.ndarray:
        """A − I (N×N), made when asked."""
        return self.A - np.eye(len(self.neighbors))
