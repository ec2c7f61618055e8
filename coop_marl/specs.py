"""The scenario's parts as typed records: frozen dataclasses with units in their docstrings.

Pure data at the bottom of the package (every layer reads them); :mod:`coop_marl.task.scenario`
assembles them into a validated :class:`~coop_marl.task.scenario.Scenario`. :func:`check_gains`
is here because controllers check gains that a caller overrides, not only scenario files.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .errors import ScenarioError

__all__ = [
    "READ_BY",
    "CameraSpec",
    "ChannelSpec",
    "DynamicsSpec",
    "EventSpec",
    "FormationSpec",
    "GainSpec",
    "InitSpec",
    "LayoutSpec",
    "ObserverSpec",
    "ObstacleSpec",
    "ReferenceSpec",
    "RewardSpec",
    "SuccessSpec",
    "TopologySpec",
    "check_gains",
    "require",
]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class LayoutSpec:
    """Where the arm bases stand. The layout is centred on the world origin.

    ``circle``: on a circle of ``radius`` [m], every arm facing the centre. ``line``: along x
    every ``spacing`` [m], facing +y. ``grid``: ``rows`` × (N / rows) every ``spacing`` [m],
    facing +y. ``explicit``: ``poses`` = one ``[x, y, z, yaw]`` [m, rad] per arm, where yaw
    turns the arm's forward direction (the tool's direction at ``home``) away from +x.
    """

    kind: Literal["circle", "line", "grid", "explicit"] = "circle"
    radius: float = 1.0
    spacing: float = 1.5
    rows: int | None = None
    poses: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True)
class TopologySpec:
    """The communication graph; see :func:`coop_marl.task.topology.build_graph`."""

    kind: Literal["ring", "line", "star", "complete", "grid", "random", "edges"] = "ring"
    edges: tuple[tuple[int, int], ...] = ()
    p: float = 0.3
    seed: int = 0
    hub: int = 0
    rows: int | None = None


@dataclass(frozen=True)
class FormationSpec:
    """Offsets r_i^rp of each end effector from the reference point [m].

    ``facing``: arm i's tool target is ``reach`` [m] in front of its base (default: the tool's
    horizontal reach at ``home``); offsets are those targets minus their centroid (z = 0).
    ``explicit``: ``offsets`` lists one ``[x, y, z]`` per arm.
    """

    kind: Literal["facing", "explicit"] = "facing"
    reach: float | None = None
    offsets: tuple[Vec3, ...] = ()


@dataclass(frozen=True)
class ReferenceSpec:
    """The desired trajectory r_d(t) of the reference point, world frame [m], [s].

    ``center`` defaults to the formation centroid at ``height``. ``circle``: radius [m],
    ``period`` [s], in the horizontal plane. ``figure8``: a lemniscate of half-width
    ``radius`` and ``period``. ``waypoints``: ``points`` visited at ``speed`` [m/s], looped
    when ``loop``. ``feedforward`` adds ρ_i ṙ_d to eq. (1) for informed arms (beyond the patent).
    """

    kind: Literal["static", "circle", "figure8", "waypoints"] = "circle"
    center: Vec3 | None = None
    height: float = 0.6
    radius: float = 0.1
    period: float = 30.0
    points: tuple[Vec3, ...] = ()
    speed: float = 0.05
    loop: bool = True
    feedforward: bool = False


@dataclass(frozen=True)
class ObstacleSpec:
    """A sphere (``size`` = (radius,)) or box (``size`` = half extents [m]).

    ``motion``: ``static`` at ``position``; ``circle`` about ``position`` with ``radius`` [m]
    and ``period`` [s] in the horizontal plane; ``path`` through ``points`` at ``speed``
    [m/s], back to the first point, forever.
    """

    shape: Literal["sphere", "box"] = "sphere"
    size: tuple[float, ...] = (0.05,)
    position: Vec3 = (0.0, 0.0, 0.5)
    motion: Literal["static", "circle", "path"] = "static"
    radius: float = 0.1
    period: float = 10.0
    points: tuple[Vec3, ...] = ()
    speed: float = 0.1
    color: tuple[float, float, float, float] = (0.8, 0.2, 0.2, 1.0)


@dataclass(frozen=True)
class ChannelSpec:
    """Every graph link's channel (``docs/network.md``); the defaults are the ideal channel.

    ``delay`` [steps]: a link hands over the newest message sent at least ``delay`` steps ago.
    ``jitter`` [steps]: each message is late on each link by a further whole number of steps
    drawn uniformly from 0..``jitter``. ``loss``: the probability that a message is lost on a
    link, independently per message and link. ``period`` [steps]: the rate limit, an arm sends
    at most one message every ``period`` steps. ``quantum``: the values sent are rounded to
    multiples of ``quantum`` (in each value's unit: m, m/s, m/s²; 0 sends them exact).
    ``capacity`` [messages]: the shared medium, a receiver hears at most ``capacity`` of its
    neighbours' messages sent in one step; when more of them send, every one of them collides
    at that receiver and is lost there (``None``: no limit).
    """

    delay: int = 0
    jitter: int = 0
    loss: float = 0.0
    period: int = 1
    quantum: float = 0.0
    capacity: int | None = None

    @property
    def ideal(self) -> bool:
        return self == ChannelSpec()

    def describe(self) -> str:
        """The channel in words (``"ideal"``, ``"delay 5 + 0..3 steps, loss 30%"``)."""
        parts = []
        if self.delay or self.jitter:
            parts.append(f"delay {self.delay}" + (f" + 0..{self.jitter}" if self.jitter else "") + " steps")
        if self.loss:
            parts.append(f"loss {self.loss:.0%}")
        if self.period > 1:
            parts.append(f"one message every {self.period} steps")
        if self.quantum:
            parts.append(f"quantum {self.quantum:g}")
        if self.capacity is not None:
            parts.append(f"a shared medium of {self.capacity} message{'s' if self.capacity != 1 else ''} per receiver and step")
        return ", ".join(parts) or "ideal"


@dataclass(frozen=True)
class EventSpec:
    """A scheduled fault or change, at ``step`` (int) or ``time`` [s] (one of the two).

    ``leave``: ``arm`` leaves — its agent terminates, the arm freezes and its links vanish.
    ``join``: ``arm`` enters with its links; an arm whose first event is a join is absent from
    the start (PettingZoo agents cannot come back once done, so an arm that left stays out).
    ``link_down`` / ``link_up``: the link ``edge`` = [i, j] of the topology drops or returns.
    ``informed``: the informed set becomes ``informed``.
    ``noise``: Gaussian noise of ``sigma`` [m] on every δ_j sent to neighbours (0 turns it off).
    ``delay``: neighbours receive δ_j from ``delay`` steps ago (0 turns it off): the channel's
    ``delay`` from then on.
    ``channel``: every link's channel becomes ``channel`` (a :class:`ChannelSpec` table; keys
    left out take their defaults, so an empty table restores the ideal channel).
    """

    kind: Literal["leave", "join", "link_down", "link_up", "informed", "noise", "delay", "channel"] = "leave"
    step: int | None = None
    time: float | None = None
    arm: int | None = None
    edge: tuple[int, int] | None = None
    informed: tuple[int, ...] = ()
    sigma: float = 0.0
    delay: int = 0
    channel: ChannelSpec | None = None

    def at_step(self, dt: float) -> int:
        """The step [1, 2, …] after which the event fires."""
        return self.step if self.step is not None else max(1, int(round(self.time / dt)))

    def describe(self) -> str:
        if self.kind in ("leave", "join"):
            return f"arm_{self.arm} {self.kind}s"
        if self.kind in ("link_down", "link_up"):
            return f"link {list(self.edge)} {'drops' if self.kind == 'link_down' else 'returns'}"
        if self.kind == "informed":
            return f"informed set becomes {list(self.informed)}"
        if self.kind == "noise":
            return f"message noise σ = {self.sigma} m"
        if self.kind == "channel":
            return f"channel becomes {(self.channel or ChannelSpec()).describe()}"
        return f"message delay = {self.delay} steps"


@dataclass(frozen=True)
class GainSpec:
    """Controller gains of ``docs/maths.md`` (used by the QP policy and the observations).

    c0 [1/s] consensus rate; c1 manipulability weight; ``manipulability`` objective variant;
    kappa1 [1/s] and epsilon [rad] joint-limit damper; kappa2 [1/s], d_safe [m] and
    d_influence [m] obstacle damper; slack_weight λ of the elastic equality.
    """

    c0: float = 5.0
    c1: float = 5.0
    manipulability: Literal["yoshikawa", "log"] = "yoshikawa"
    kappa1: float = 4.0
    epsilon: float = 0.1
    kappa2: float = 2.0
    d_safe: float = 0.05
    d_influence: float = 0.3
    slack_weight: float = 1.0e4


@dataclass(frozen=True)
class ObserverSpec:
    """The neighbour-only reference observer every arm runs (:mod:`coop_marl.comm.observer`).

    ``gain`` g: the consensus weight of one step (dimensionless). Stable iff g·λ_max < 2 for the
    graph's observer modes (checked when the scenario loads); any 0 < g ≤ 1 is stable on every
    graph, and 1 converges fastest on the bundled ones.
    """

    gain: float = 1.0


@dataclass(frozen=True)
class RewardSpec:
    """Per-agent reward weights; ``mode="team"`` gives every agent the team mean.

    ``error_form``: the tracking error's term, ``"linear"`` −w_error·e [e in m], or ``"log"``
    −w_error·ln(1 + e/error_scale) (``error_scale`` [m]), which still pays for going from 1 mm
    to 0.01 mm where the linear term pays 1e-3 per step (``docs/environment.md``).

    ``message_cost``: the price of a message, taken from the arm's reward on every step it
    sends (``info["messages_sent"]``; ``docs/network.md``); 0, the default, prices none.
    """

    mode: Literal["individual", "team"] = "individual"
    error_form: Literal["linear", "log"] = "linear"
    error_scale: float = 1e-4
    w_error: float = 1.0
    w_manipulability: float = 0.1
    w_effort: float = 0.01
    w_limit: float = 1.0
    w_intrusion: float = 1.0
    w_collision: float = 10.0
    message_cost: float = 0.0


@dataclass(frozen=True)
class DynamicsSpec:
    """Dynamic-mode physics: sub-steps per env step, gravity [m/s²], and model mismatch.

    ``actuator_lag`` [s] first-order time constant of the velocity motors; ``joint_friction``
    joint damping [N·m·s/rad]; ``payload`` [kg] added to the tool link; ``sensor_noise`` [rad]
    standard deviation on measured joint angles (and /dt on velocities).
    """

    substeps: int = 2
    gravity: float = -9.81
    actuator_lag: float = 0.0
    joint_friction: float = 0.0
    payload: float = 0.0
    sensor_noise: float = 0.0


@dataclass(frozen=True)
class InitSpec:
    """Initial joint angles: ``home`` plus uniform noise of ±``q_noise`` [rad] from the seed."""

    q_noise: float = 0.2


@dataclass(frozen=True)
class SuccessSpec:
    """When an episode counts as a success (the board's ``success``, ``time_to_formation`` and
    ``time_in_formation`` records; ``docs/scenarios.md``, "Success").

    ``tolerance`` [m]: a step is *in formation* when every arm in the system is within it of its
    target (‖δ_i − r_d‖ ≤ tolerance). ``window`` [s]: an episode succeeds when every one of its
    last ``window`` seconds of steps (the whole episode if it is shorter) is in formation and no
    agent-step broke a limit or came closer than d_safe. 1 mm: the iiwa and the Panda repeat to
    about ±0.1 mm, and ``qp_observer``'s converged errors on the bundled scenarios sit at
    0.0001–0.44 mm. 2 s: it enters 1 mm within 1.3–2.2 s on the nominal ones, and the quick
    board's episodes last 6 s.
    """

    tolerance: float = 1e-3
    window: float = 2.0


@dataclass(frozen=True)
class CameraSpec:
    """``rgb_array`` camera: image size [px], look-at ``target`` [m], distance [m], yaw/pitch [deg]."""

    width: int = 320
    height: int = 240
    target: Vec3 | None = None
    distance: float | None = None
    yaw: float = 30.0
    pitch: float = -35.0


#: (table, key) → the kinds of that table that read the key; the other kinds ignore it (a key
#: of these tables not named here is read by every kind)
READ_BY = {
    ("layout", "radius"): ("circle",), ("layout", "spacing"): ("line", "grid"), ("layout", "rows"): ("grid",),
    ("layout", "poses"): ("explicit",),
    ("topology", "edges"): ("edges",), ("topology", "p"): ("random",), ("topology", "seed"): ("random",),
    ("topology", "hub"): ("star",), ("topology", "rows"): ("grid",),
    ("formation", "reach"): ("facing",), ("formation", "offsets"): ("explicit",),
    ("reference", "center"): ("static", "circle", "figure8"), ("reference", "height"): ("static", "circle", "figure8"),
    ("reference", "radius"): ("circle", "figure8"), ("reference", "period"): ("circle", "figure8"),
    ("reference", "points"): ("waypoints",), ("reference", "speed"): ("waypoints",), ("reference", "loop"): ("waypoints",),
}


def require(ok: bool, message: str) -> None:
    if not ok:
        raise ScenarioError(message)


def check_gains(g: GainSpec, dt: float) -> None:
    """Raise ScenarioError unless the controller gains are usable at control period dt [s]."""
    for key in ("c0", "kappa1", "kappa2", "epsilon", "d_influence", "slack_weight"):
        require(getattr(g, key) > 0, f"gains.{key} = {getattr(g, key)} must be > 0")
    require(g.c1 >= 0, f"gains.c1 = {g.c1} must be >= 0 (0 gives the minimum-norm controller)")
    require(g.d_safe >= 0, f"gains.d_safe = {g.d_safe} must be >= 0 [m]")
    require(
        g.d_influence > g.d_safe,
        f"gains.d_influence = {g.d_influence} must exceed d_safe = {g.d_safe} [m]",
    )
    require(
        g.c0 * dt < 1.0,
        f"c0·dt = {g.c0}·{dt} = {g.c0 * dt:g} must be < 1 for a stable discrete consensus "
        "step; lower c0 or dt",
    )
    require(
        g.kappa1 * dt < 1.0,
        f"kappa1·dt = {g.kappa1 * dt:g} must be < 1 so the joint-limit damper cannot overshoot; "
        "lower kappa1 or dt",
    )
    require(
        g.kappa2 * dt < 1.0,
        f"kappa2·dt = {g.kappa2 * dt:g} must be < 1 so the obstacle damper cannot overshoot; "
        "lower kappa2 or dt",
    )


