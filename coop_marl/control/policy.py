"""The hand-written policies: the patent's distributed QP (and its variants), zero and random.

A policy is bound to one env and maps observations to actions (dicts keyed by agent). It may
read ``env.unwrapped.local_view(agent)`` for each agent it acts for, one agent at a time: the
distributed QP of each arm sees only that arm's local view. :mod:`coop_marl.policies` holds the
registry that names them beside the learned ones.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import numpy as np

from ..comm.channel import MESSAGE_BYTES
from ..comm.protocol import EventTriggered, Protocol, SendRule, Silent
from ..errors import PolicyError, nearest
from ..specs import GainSpec, check_gains
from .batch import BatchQP, batch_unavailable
from .controller import QP_STATUS, DistributedQP, QPReport
from .solver import DEFAULT_SOLVER, check_solver
from .terms import Variant, configured_terms

__all__ = ["BASE_POLICIES", "PRIVILEGED", "Policy", "PrivilegedPolicy", "QPPolicy", "RandomPolicy", "ZeroPolicy", "build", "lag_ahead",
           "make_base"]


class Policy:
    """Base class: bound to one env, maps observations to actions for ``env.agents``.

    ``protocol``: the arms' communication protocol the policy needs (``docs/network.md``),
    installed on the env when the policy is built; None keeps the env's."""

    name = "policy"
    protocol: Protocol | None = None

    def __init__(self, env):
        self.env = env
        if self.protocol is not None:
            env.unwrapped.use_protocol(self.protocol)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def reset(self, seed: int | None = None) -> None:
        """Forget per-episode state (called by rollouts after ``env.reset``)."""


class ZeroPolicy(Policy):
    """Every arm holds still."""

    name = "zero"
    protocol = Protocol(send=Silent())

    def __call__(self, observations):
        m = self.env.unwrapped.robot.dof
        return {a: np.zeros(m) for a in self.env.agents}

    def command_rows(self, load: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`QPPolicy.command_rows`'s form: ``(u, arms)``, every arm's zero command at its
        row of ``u`` (N, m) and the live arms in the order of ``env.agents``."""
        base = self.env.unwrapped
        return np.zeros((len(base.possible_agents), base.robot.dof)), base.live_arms


class RandomPolicy(Policy):
    """Uniform joint velocities inside each arm's velocity box, seeded."""

    name = "random"
    protocol = Protocol(send=Silent())

    def __init__(self, env, seed: int = 0):
        super().__init__(env)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def __call__(self, observations):
        out = {}
        for a in self.env.agents:
            box = self.env.action_space(a)
            out[a] = self.rng.uniform(box.low, box.high).astype(float)
        return out


class QPPolicy(Policy):
    """The patent's distributed QP (``docs/maths.md``) for every arm, each from its own local view.

    Args:
        env: the env (or a wrapper of it).
        c1: manipulability weight (None: the scenario's).
        solver: QP backend (None: the default, :data:`coop_marl.control.solver.DEFAULT_SOLVER`).
        centralised: use the all-to-all view (every arm hears every arm and the reference).
        feedforward: add ρ_i ṙ_d for informed arms (None: the scenario's setting).
        observer: command towards each arm's reference estimate with its feed-forward
            (``qp_observer``; :mod:`coop_marl.comm.observer`) instead of eq. (1)'s r_d.
        predict: with ``observer``, the channel-aware form (``qp_aware``): every neighbour's δ_j
            and estimate predicted over its message's age (``docs/network.md``).
        relay: with ``predict``, on a channel that can make messages late every arm relays the
            freshest reference sample it knows instead of averaging estimates (``qp_aware``;
            :func:`coop_marl.comm.observer.relay`); ``"always"``: on the ideal channel too (where
            ``qp_aware`` is otherwise ``qp_observer`` bit for bit).
        send: when the arms send (a :class:`~coop_marl.comm.protocol.SendRule`; None: every
            step). ``qp_event`` sends event-triggered.
        batched: every arm's QP in one compiled pass (:mod:`coop_marl.control.batch`); None:
            wherever it can stand for the per-arm controllers (the bundled terms with daqp, no
            warm start), False: the per-arm reference path, True: the compiled pass or an error
            saying why not.
        **gains: any other :class:`~coop_marl.specs.GainSpec` field (c0, kappa1, …).

    Each step's ``qp_status``, ``qp_slack`` and ``qp_solve_time`` reach ``info[agent]`` (on the
    compiled path ``qp_solve_time`` is the pass's wall time shared equally among the arms).

    A call reads each arm's local view from its env (the Jacobians and neighbours' messages are
    not in the observation), not the ``observations`` it is given, and commands ``env.agents``.
    """

    name = "qp"

    def __init__(self, env, c1: float | None = None, solver: str | None = None, centralised: bool = False,
                 feedforward: bool | None = None, warm_start: bool | None = None, observer: bool = False,
                 predict: bool = False, send: SendRule | None = None, batched: bool | None = None, relay: bool = False,
                 **gains: Any):
        if batched not in (None, True, False):
            raise PolicyError(f"batched = {batched!r}; expected True (the compiled pass), False (the per-arm reference "
                              "path) or None (the compiled pass where it can stand for the controller)")
        if predict and not observer:
            raise PolicyError("predict=True is the observer's channel-aware form; pass observer=True too")
        if relay not in (False, True, "always"):
            raise PolicyError(f"relay = {relay!r}; expected True (where messages can be late), 'always' or False")
        if relay and not predict:
            raise PolicyError("relay=True is the channel-aware observer's; pass observer=True and predict=True too")
        if send is not None and not isinstance(send, SendRule):
            raise PolicyError(f"send must be a coop_marl.comm.protocol.SendRule; got {send!r}")
        if predict or send is not None:
            self.protocol = Protocol(send=send or Protocol().send, predict=predict, relay=relay)
        if solver is not None:
            check_solver(solver)  # (here, not at the first step)
        super().__init__(env)
        base = env.unwrapped
        _refuse_unknown(gains)
        if c1 is not None:
            gains["c1"] = c1
        self.gains = dataclasses.replace(base.scenario.gains, **gains)
        check_gains(self.gains, base.scenario.dt)
        self.centralised = centralised
        ff = base.scenario.reference.feedforward if feedforward is None else feedforward
        terms = configured_terms(self.gains, Variant(observer, ff, predict))
        #: each agent's per-arm controller, made when first asked for (the compiled pass needs none: 10,000
        #: arms would build 10,000 for nothing)
        self.controllers = _Controllers(base.possible_agents,
                                        lambda: DistributedQP(self.gains, ff, solver or DEFAULT_SOLVER, warm_start, observer, terms=terms))
        self._reports: dict[str, QPReport] = {}
        self._batch_reports: tuple | None = None
        reason = batch_unavailable(terms, solver or DEFAULT_SOLVER, warm_start, {})
        if batched and reason:
            raise PolicyError(f"batched=True, but the compiled pass cannot stand for this controller: {reason}")
        #: the compiled pass of every arm's QP (None: the per-arm controllers, :attr:`controllers`)
        self.batch = BatchQP(self.gains, observer, ff, predict) if batched is not False and not reason else None

    @property
    def last_reports(self) -> dict[str, QPReport]:
        """The last call's :class:`QPReport` of every arm it commanded."""
        if self._batch_reports is not None:
            agents, status, slack, seconds = self._batch_reports
            self._reports = {a: QPReport(QP_STATUS[c], s, seconds, "daqp") for a, c, s in zip(agents, status, slack)}
            self._batch_reports = None
        return self._reports

    def reset(self, seed: int | None = None) -> None:
        for c in self.controllers.values():
            c.reset()

    def __call__(self, observations):
        base = self.env.unwrapped
        actions = {}
        load = None
        if self.centralised:  # every arm's message reaches every other arm: the all-to-all load
            others = int(base.schedule.active.sum()) - 1
            load = {"messages_sent": 1, "link_messages": others, "bytes_sent": others * MESSAGE_BYTES, "messages_collided": 0}
        if self.batch is not None:
            return self._batched(base, load)
        self._batch_reports = None
        for a in self.env.agents:
            u, report = self.controllers[a].command(base.local_view(a, centralised=self.centralised))
            actions[a] = u
            self._reports[a] = report
            base.annotate(a, report.info() if load is None else {**report.info(), **load})
        return actions

    def _batched(self, base, load: dict | None) -> dict[str, np.ndarray]:
        u, arms = self.command_rows(load)
        return {a: u[i] for a, i in zip(base.agents, arms.tolist())}

    def command_rows(self, load: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The compiled pass for this step: ``(u, arms)``, every arm's command at its row of
        ``u`` (N, m) [rad/s] (zeros for arms outside the system) and the live arms in the order
        of ``env.agents``; each live agent's QP report annotated as :meth:`__call__` does."""
        base = self.env.unwrapped
        agents, arms = base.agents, base.live_arms
        if not agents:
            return np.zeros((len(base.possible_agents), base.robot.dof)), arms
        u, status, slack, seconds = self.batch(base.system, arms, self.centralised)
        share = seconds / len(agents)
        codes, slacks = status[arms].tolist(), slack[arms].tolist()
        self._batch_reports = (list(agents), codes, slacks, share)
        if load is None:
            base.annotate_each(agents, [{"qp_status": c, "qp_slack": s, "qp_solve_time": share} for c, s in zip(codes, slacks)])
        else:
            base.annotate_each(agents, [{"qp_status": c, "qp_slack": s, "qp_solve_time": share, **load} for c, s in zip(codes, slacks)])
        return u, arms


class PrivilegedPolicy(QPPolicy):
    """``qp_privileged``, the ceiling of the board's scale: ``qp_observer``'s QP given what no
    arm can know (``docs/leaderboard.md``, "The privileged row").

    * Every arm's view is :meth:`~coop_marl.system.ArmSystem.privileged_view`: the true state,
      the exact r_d, ṙ_d and r̈_d (ρ_i = 1; the estimate the observer form commands towards is
      the truth), the current neighbours' true δ_j of this step (an ideal channel).
    * The obstacles' paths: the QP's obstacle rows already carry each obstacle's true velocity;
      the row keeps them as they are (a look-ahead would be another QP, not the reference's).
    * The plant's parameters (dynamic physics): the true state above is free of the sensor
      noise. ``lag=True`` also commands ahead of a known actuator lag: each command is the one
      whose first-order lag makes the motors' target average the QP's command over the period
      (:func:`lag_ahead`), from the motors' true target now, clipped to the velocity limits.
      Off by default: on mismatch4 it lowers the final error (0.080 → 0.033 mm, seed 0) but
      raises the mean error the score reads (5.25 → 5.59 mm), the motors' torque limits and the
      payload not following the amplified targets of the first second. Friction, payload and
      torque limits are left to the motors.

    Always the per-arm path (the compiled pass reads the arms' own knowledge)."""

    name = "qp_privileged"

    def __init__(self, env, lag: bool = False, **kw: Any):
        if lag not in (True, False):
            raise PolicyError(f"lag = {lag!r}; expected True (command ahead of a known actuator lag) or False")
        for key in ("observer", "predict", "relay", "centralised", "send", "batched"):
            if key in kw:
                raise PolicyError(f"qp_privileged takes no {key!r}: it is qp_observer's QP on the true state, every arm "
                                  "informed, over an ideal channel; leave it out")
        super().__init__(env, observer=True, batched=False, **kw)
        self.lag = lag

    def __call__(self, observations):
        base = self.env.unwrapped
        system, names, index = base.system, base.possible_agents, base.agent_index
        actions = {}
        self._batch_reports = None
        for a in self.env.agents:
            u, report = self.controllers[a].command(system.privileged_view(index[a], names))
            actions[a] = u
            self._reports[a] = report
            base.annotate(a, report.info())
        s = base.scenario
        if self.lag and s.physics == "dynamic" and s.dynamics.actuator_lag > 0 and actions:
            rows = [index[a] for a in actions]
            ahead = lag_ahead(np.array(list(actions.values())), system.world.command[rows], s.dt, s.dynamics.actuator_lag,
                              s.dynamics.substeps)
            vmax = system.vmax
            actions = {a: np.clip(u, -vmax, vmax) for a, u in zip(actions, ahead)}
        return actions


def lag_ahead(u: np.ndarray, target: np.ndarray, dt: float, lag: float, substeps: int) -> np.ndarray:
    """The command that makes a first-order actuator lag's motor target average ``u`` over one
    period [rad/s]. The world moves the target c towards the command x each of its ``substeps``
    sub-steps h = dt / substeps by c ← c + β (x − c), β = h / (lag + h), so from ``target`` c₀
    its mean over the sub-steps is x + γ (c₀ − x) with γ = mean_k (1 − β)^k (k = 1 … substeps);
    x = (u − γ c₀) / (1 − γ)."""
    h = dt / substeps
    keep = 1.0 - h / (lag + h)
    gamma = float(np.mean(keep ** np.arange(1, substeps + 1)))
    return (u - gamma * target) / (1.0 - gamma)


class _Controllers(dict):
    """agent → its :class:`DistributedQP`, made on first access (iterating gives the ones made)."""

    def __init__(self, agents, make):
        super().__init__()
        self._agents, self._make = frozenset(agents), make

    def __missing__(self, agent):
        if agent not in self._agents:
            raise KeyError(agent)
        made = self[agent] = self._make()
        return made


def _refuse_unknown(keywords: dict, name: str = "QP", own: tuple[str, ...] = ()) -> None:
    """PolicyError naming ``keywords`` that neither the QP policy (its parameters and the gains)
    nor ``own`` (the keywords of the registry entry ``name`` built on it) takes, with the nearest."""
    valid = sorted(f.name for f in dataclasses.fields(GainSpec))
    named = [k for k in inspect.signature(QPPolicy.__init__).parameters if k not in {"self", "env", "gains", *valid}]
    unknown = sorted(set(keywords) - {*valid, *named, *own})
    if unknown:
        said = ", ".join(f"{k!r}{nearest(k, [*own, *named, *valid])}" for k in unknown)
        takes = f"{name} takes {list(own)}, the QP policy's {named}" if own else f"a QP policy takes {named}"
        raise PolicyError(f"unknown {name} keyword{'s' if len(unknown) > 1 else ''} {said}; {takes} and the gains {valid}")


def _qp_event(env, threshold: float = EventTriggered.threshold, horizon: float = EventTriggered.horizon,
              boost: float = EventTriggered.boost, decay: float = EventTriggered.decay,
              retransmit: bool = EventTriggered.retransmit, **kw) -> QPPolicy:
    """``qp_event``: ``qp_aware`` (its observer, prediction and relay), sending by :class:`EventTriggered`'s rule."""
    _refuse_unknown(kw, "qp_event", ("threshold", "horizon", "boost", "decay", "retransmit"))
    return QPPolicy(env, **{"relay": True, **kw, "observer": True, "predict": True,
                            "send": EventTriggered(threshold, horizon, boost, decay, retransmit)})


#: The hand-written policies by registry name (also the bases a residual policy can act on).
BASE_POLICIES = {
    "qp": QPPolicy,
    "qp_minnorm": lambda env, **kw: QPPolicy(env, **{**kw, "c1": 0.0}),
    "qp_central": lambda env, **kw: QPPolicy(env, **{**kw, "centralised": True}),
    "qp_observer": lambda env, **kw: QPPolicy(env, **{**kw, "observer": True}),
    "qp_aware": lambda env, **kw: QPPolicy(env, **{"relay": True, **kw, "observer": True, "predict": True}),
    "qp_event": _qp_event,
    "qp_privileged": PrivilegedPolicy,
    "zero": ZeroPolicy,
    "random": RandomPolicy,
}


#: the privileged rows: the ceiling of the board's scale, not competitors (the board marks them, and
#: ranks and computes P(improvement) without them)
PRIVILEGED = frozenset({"qp_privileged"})


def build(registry: dict, name: str, env, kind: str = "policy", **kwargs: Any) -> Policy:
    """``registry[name](env, **kwargs)``, named ``name``; an unknown name lists the known ones."""
    try:
        factory = registry[name]
    except KeyError:
        raise PolicyError(f"unknown {kind} {name!r}{nearest(name, registry)}; registered policies are {sorted(registry)}") from None
    _check_keywords(factory, name, kind, kwargs)
    policy = factory(env, **kwargs)
    policy.name = name
    return policy


def _check_keywords(factory, name: str, kind: str, kwargs: dict) -> None:
    """PolicyError for a keyword ``factory(env, ...)`` has no parameter for, naming the ones it
    has (a factory taking ``**kw`` checks its own, as the QP policies do)."""
    try:
        params = list(inspect.signature(factory).parameters.values())[1:]  # (after the env)
    except (TypeError, ValueError):  # no signature to read: the call says
        return
    if any(p.kind == p.VAR_KEYWORD for p in params):
        return
    takes = [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    unknown = [k for k in kwargs if k not in takes]
    if unknown:
        said = ", ".join(f"{k!r}{nearest(k, takes)}" for k in unknown)
        raise PolicyError(f"{kind} {name!r} takes no keyword {said}; it takes {takes or 'none'}")


def make_base(name: str, env, **kwargs: Any) -> Policy:
    """The hand-written policy ``name`` bound to ``env``."""
    return build(BASE_POLICIES, name, env, "base policy", **kwargs)
