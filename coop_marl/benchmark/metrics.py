"""The leaderboard's metrics, one :class:`Metric` record each: what the rollout accumulates over
an episode and what every report (tables, JSON/CSV, plots) titles, formats and explains.

A metric is a :class:`Metric` subclass (registering is subclassing, like the QP terms): a
``key``, a ``title`` (with its unit), a ``fmt`` for one value, a ``note`` printed under every
table, ``higher_is_better`` (which way a ranking by it goes; None: not a ranking metric), and
per episode ``step`` (called after every env step) and ``value`` (once at the end). A new metric
is one such class in a module imported before the board runs (``docs/extending.md``); the
rollout makes a fresh instance of every registered metric for each episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..control.controller import QP_STATUS

__all__ = ["METRICS", "Episode", "Metric", "column_notes", "formation", "in_formation", "is_violation"]

_ELASTIC, _FAILED = QP_STATUS.index("elastic"), QP_STATUS.index("failed")


def is_violation(info: dict) -> bool:
    """One agent-step broke a constraint: its info's ``cost`` (the step record's
    :func:`~coop_marl.views.step.constraint_cost`: a joint-angle or joint-velocity limit, or a
    distance below d_safe) is above 0. Every report of this package counts violations with this."""
    return info["cost"] > 0


@dataclass
class Episode:
    """What a rollout knows of its episode, handed to every metric.

    ``env`` the PettingZoo env; ``policy`` the registry name of the job's policy and
    ``uses_qp`` whether a QP acts (the QP family, and the residuals on it); ``agent_steps`` and
    ``control_seconds`` (wall clock inside the policy) so far; ``last`` every agent's latest
    info; ``error_curve`` and ``mu_curve`` the mean over live arms of the tracking error [m]
    and μ at each step.
    """

    env: Any
    policy: str
    uses_qp: bool
    agent_steps: int = 0
    control_seconds: float = 0.0
    last: dict[str, dict] = field(default_factory=dict)
    error_curve: list[float] = field(default_factory=list)
    mu_curve: list[float] = field(default_factory=list)

    @property
    def d_safe(self) -> float:
        return self.env.scenario.gains.d_safe

    @property
    def active(self) -> list[str]:
        """The arms in the system at the end (those that left or never joined are not)."""
        env = self.env
        return [a for a, on in zip(env.possible_agents, env.schedule.active) if on]


#: every registered metric class by key, in registration order (the reports' column order)
METRICS: dict[str, type[Metric]] = {}


class Metric:
    """One number per episode; see the module docstring."""

    key: ClassVar[str]
    title: ClassVar[str]
    fmt: ClassVar[str] = "{:.3g}"
    note: ClassVar[str] = ""
    higher_is_better: ClassVar[bool | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "key" in cls.__dict__:
            METRICS[cls.key] = cls

    def step(self, ep: Episode, rewards: dict[str, float], infos: dict[str, dict]) -> None:
        """After each env step (``rewards``, ``infos``: the step's, live agents only)."""

    def value(self, ep: Episode) -> float:
        raise NotImplementedError


def column_notes() -> str:
    """What each column means, printed under every table: every metric's note."""
    return "; ".join(f"{cls.title}: {cls.note}" for cls in METRICS.values() if cls.note) + "."


class TeamReturn(Metric):
    key, title, fmt, higher_is_better = "team_return", "team return", "{:.1f}", True
    note = "sum over the episode of the mean reward of the live arms"

    def __init__(self):
        self.total = 0.0

    def step(self, ep, rewards, infos):
        self.total += float(np.mean(list(rewards.values())))

    def value(self, ep):
        return self.total


class FinalError(Metric):
    key, title, higher_is_better = "final_error_mm", "final error [mm]", False
    note = "mean ‖δ_i − r_d‖ at the last step over the arms in the system then"

    def value(self, ep):
        return 1e3 * float(np.mean([ep.last[a]["tracking_error"] for a in ep.active]))


class MeanError(Metric):
    key, title, higher_is_better = "mean_error_mm", "mean error [mm]", False
    note = "the live arms' mean ‖δ_i − r_d‖, averaged over the episode's steps"

    def value(self, ep):
        return 1e3 * float(np.mean(ep.error_curve))


class MeanManipulability(Metric):
    key, title, fmt, higher_is_better = "mean_mu", "mean μ", "{:.4f}", True
    note = "Yoshikawa manipulability, the live arms' mean averaged over the steps"

    def value(self, ep):
        return float(np.mean(ep.mu_curve))


class MinDistance(Metric):
    key, title, fmt, higher_is_better = "min_distance_mm", "min distance [mm]", "{:.0f}", True
    note = ("closest approach of any arm link to an obstacle or another arm (∞: none within the influence distance; "
            "negative: penetration)")

    def __init__(self):
        self.low = math.inf

    def step(self, ep, rewards, infos):
        for i in infos.values():
            self.low = min(self.low, i["min_obstacle_distance"])

    def value(self, ep):
        return 1e3 * self.low


class Violations(Metric):
    key, title, fmt, higher_is_better = "violations", "violations", "{:.0f}", False
    note = "agent-steps that broke a joint-angle or joint-velocity limit or came closer than d_safe"

    def __init__(self):
        self.count = 0

    def step(self, ep, rewards, infos):
        self.count += sum(is_violation(i) for i in infos.values())

    def value(self, ep):
        return float(self.count)


class Links(Metric):
    key, title, fmt = "links", "links", "{:.0f}"
    note = "messages' edges (all-to-all for qp_central, 0 for policies that do not communicate)"

    def value(self, ep):
        n = ep.env.scenario.num_arms
        if ep.policy == "qp_central":
            return float(n * (n - 1) // 2)
        if ep.policy in ("zero", "random"):
            return 0.0
        return float(ep.env.topology.num_links)


class _PerAgentStep(Metric):
    """The mean over the episode's agent-steps of one numeric info entry."""

    entry: ClassVar[str]

    def __init__(self):
        self.total = 0.0

    def step(self, ep, rewards, infos):
        entry = self.entry
        self.total += sum(i.get(entry, 0) for i in infos.values())

    def value(self, ep):
        return self.total / max(ep.agent_steps, 1)


class Messages(_PerAgentStep):
    key, title, fmt, entry, higher_is_better = "messages", "messages [/agent-step]", "{:.3f}", "messages_sent", False
    note = "messages an arm sent per step (one broadcast to its neighbours; docs/network.md), as sent"


class Bytes(_PerAgentStep):
    key, title, fmt, entry, higher_is_better = "bytes", "bytes [/agent-step]", "{:.0f}", "bytes_sent", False
    note = "bytes the arm's links carried per step (each copy of a message over a live link)"


class Collided(_PerAgentStep):
    key, title, fmt, entry, higher_is_better = "collided", "collided [/agent-step]", "{:.3f}", "messages_collided", False
    note = ("messages that collided at an arm per step (more of its neighbours sent in the step than the shared medium's "
            "capacity; 0 without a capacity)")


class ControllerTime(Metric):
    key, title, fmt, higher_is_better = "controller_us", "controller [µs/agent-step]", "{:.1f}", False
    note = "wall-clock time of the policy per agent-step"

    def value(self, ep):
        return 1e6 * ep.control_seconds / max(ep.agent_steps, 1)


class _StatusRate(Metric):
    code: ClassVar[int]

    def __init__(self):
        self.count = 0

    def step(self, ep, rewards, infos):
        self.count += sum(i.get("qp_status") == self.code for i in infos.values())

    def value(self, ep):
        return self.count / max(ep.agent_steps, 1) if ep.uses_qp else math.nan


class ElasticRate(_StatusRate):
    key, title, fmt, code, higher_is_better = "elastic_rate", "QP elastic", "{:.1%}", _ELASTIC, False
    note = "share of agent-steps whose QP relaxed its equality"


class FailedRate(_StatusRate):
    key, title, fmt, code, higher_is_better = "failed_rate", "QP failed", "{:.1%}", _FAILED, False
    note = "share of agent-steps whose QP found no solution (– for policies without a QP)"


def in_formation(worst: np.ndarray, tolerance: float) -> np.ndarray:
    """(K,) bool: at each step, every arm in the system within ``tolerance`` [m] of its target,
    from ``worst`` (K,), the largest ‖δ_i − r_d‖ over the arms in the system at each step [m].
    An arm exactly at the tolerance is in formation."""
    return np.asarray(worst, dtype=float) <= tolerance


def formation(worst, dt: float, tolerance: float, window: float, broke: bool = False) -> tuple[float, float, float]:
    """``(success, time_to_formation, time_in_formation)`` of an episode whose step k (k = 1 … K,
    at time k·dt [s]) has the largest error ``worst[k-1]`` [m] over the arms in the system then.

    * time_to_formation [s]: k*·dt for the first step k* from which every step to the episode's
      end is in formation (:func:`in_formation`); ∞ when its last step is not.
    * time_in_formation: the share of the K steps in formation.
    * success: 1.0 when the last round(window / dt) steps (at least one; the whole episode if it
      is shorter) are in formation and nothing ``broke`` (a limit, d_safe, a contact), else 0.0.

    An episode of no step is NaN on all three."""
    inside = in_formation(worst, tolerance)
    k = len(inside)
    if k == 0:
        return math.nan, math.nan, math.nan
    out = np.flatnonzero(~inside)
    if not inside[-1]:
        ttf = math.inf
    else:
        ttf = (int(out[-1]) + 2) * dt if len(out) else dt
    last = min(k, max(1, int(round(window / dt))))
    ok = bool(inside[-last:].all()) and not broke
    return float(ok), ttf, float(inside.mean())


class _Formation(Metric):
    """One of the formation records: the largest error over the arms in the system at each step,
    and whether any agent-step broke a limit, came closer than d_safe (:func:`is_violation`) or
    touched something (its ``collision`` flag, or a distance of 0 or less) (:func:`formation`)."""

    index: ClassVar[int]

    def __init__(self):
        self.worst: list[float] = []
        self.broke = False

    def step(self, ep, rewards, infos):
        if infos:
            self.worst.append(max(i["tracking_error"] for i in infos.values()))
            if not self.broke:
                self.broke = any(is_violation(i) or i.get("collision") or i["min_obstacle_distance"] <= 0 for i in infos.values())

    def value(self, ep):
        spec = ep.env.scenario.success
        return formation(self.worst, ep.env.scenario.dt, spec.tolerance, spec.window, self.broke)[self.index]


class Success(_Formation):
    key, title, fmt, index, higher_is_better = "success", "success", "{:.0%}", 0, True
    note = ("every arm in the system within the scenario's success.tolerance (1 mm) of its target over the episode's last "
            "success.window (2 s), no limit broken, nothing closer than d_safe (docs/scenarios.md)")


class TimeToFormation(_Formation):
    key, title, fmt, index, higher_is_better = "time_to_formation", "time to formation [s]", "{:.2f}", 1, False
    note = "the time of the first step from which every step to the end is in formation (∞: not in formation at the end)"


class TimeInFormation(_Formation):
    key, title, fmt, index, higher_is_better = "time_in_formation", "time in formation", "{:.0%}", 2, True
    note = "the share of the episode's steps in formation"
