"""The arms' communication protocol: when each arm sends (a :class:`SendRule`), and whether its
reference observer predicts received estimates over their age (``docs/network.md``).

A policy that needs its own installs it on the env it is bound to
(:meth:`coop_marl.env.CoopArmsEnv.use_protocol`); the channel (:mod:`coop_marl.comm.channel`)
asks the rule every step which arms send, then applies its rate limit. A rule sees the
channel (``channel.last_sent``, ``channel.last_step``, ``channel.requested``,
:meth:`~coop_marl.comm.channel.Channel.prediction_error`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["EventTriggered", "EveryStep", "Protocol", "Requested", "SendRule", "Silent"]


class SendRule:
    """When an arm sends (the channel's rate limit applies on top). Subclasses set ``name`` and
    implement :meth:`wants`."""

    name: ClassVar[str] = "rule"

    def wants(self, channel, t: int, message: np.ndarray) -> np.ndarray:
        """(N,) bool: which arms want to send ``message`` (N, 12) at step ``t``."""
        raise NotImplementedError

    def describe(self) -> str:
        return self.name


@dataclass(frozen=True)
class EveryStep(SendRule):
    """Every arm sends every step (the patent's scheme, and the default)."""

    name: ClassVar[str] = "every step"

    def wants(self, channel, t, message):
        return channel.everyone


@dataclass(frozen=True)
class Silent(SendRule):
    """No arm sends (policies that use no messages: ``zero``, ``random``)."""

    name: ClassVar[str] = "silent"

    def wants(self, channel, t, message):
        return channel.no_one


@dataclass(frozen=True)
class EventTriggered(SendRule):
    """Send when the message has moved more than ``threshold`` [m] from what the receivers
    predict of the last one sent: the event-triggered consensus rule (Dimarogonas, Frazzoli &
    Johansson, IEEE TAC 57(5), 2012; Seyboth, Dimarogonas & Johansson, Automatica 49(1), 2013)
    with the receivers' model-based prediction (Garcia & Antsaklis, IEEE TAC 58(2), 2013).

    The last message m_i(u), τ = (t − u) dt, is predicted with the motion it carries:
    δ̂ = δ_u + τ δ̇_u + ½ τ² â_u, r̂ = r̂_u + τ v̂_u + ½ τ² â_u, v̂ = v̂_u + τ â_u; the arm sends
    when the largest coordinate of δ_i − δ̂, r̂_i − r̂ or ``horizon`` · (v̂_i − v̂) exceeds

        h(t) = threshold · (1 + boost · exp(−t / decay))     [m]

    — Seyboth et al.'s time-dependent threshold c0 + c1 e^{−αt}: lenient while the formation
    converges, ``threshold`` once it has. ``horizon`` [s]: how long a velocity error may act
    before it counts as its displacement; ``decay`` [s] (``docs/network.md``).

    On a poor channel: a quantised channel's quantum is a dead band (each coordinate's first
    quantum of difference does not count: rounding alone moves a value that much, and a
    threshold below it would be met every step); with ``retransmit`` an arm whose last message
    some receiver has not got once it had time to arrive sends again
    (:meth:`~coop_marl.comm.channel.Channel.unheard`: the receivers' ages tell it, as a link
    layer's acknowledgements do), so a lost message is not taken as heard.
    """

    threshold: float = 3e-5
    horizon: float = 7.0
    boost: float = 300.0
    decay: float = 1.0
    retransmit: bool = True
    name: ClassVar[str] = "event-triggered"

    def limit(self, t: int, dt: float) -> float:
        """h(t) [m] at step ``t`` (period ``dt`` [s])."""
        return self.threshold * (1.0 + self.boost * math.exp(-t * dt / self.decay)) if self.boost else self.threshold

    def wants(self, channel, t, message):
        err = channel.prediction_error(t, message, self.horizon, channel.link.quantum)
        wants = err > self.limit(t, channel.dt) * channel.gate
        return wants | channel.unheard(t) if self.retransmit else wants

    def describe(self) -> str:
        return f"event-triggered ({self.threshold * 1e3:g} mm{'' if self.retransmit else ', no retransmission'})"

    def __post_init__(self):
        for key in ("threshold", "horizon", "boost"):
            if not (getattr(self, key) >= 0 and math.isfinite(getattr(self, key))):
                raise ValueError(f"EventTriggered.{key} = {getattr(self, key)!r} must be a finite number >= 0")
        if not (self.decay > 0 and math.isfinite(self.decay)):
            raise ValueError(f"EventTriggered.decay = {self.decay!r} must be a finite number of seconds > 0")


@dataclass(frozen=True)
class Requested(SendRule):
    """The arms a learned policy asked to send this step (the env's ``"send"`` action mode)."""

    name: ClassVar[str] = "requested"

    def wants(self, channel, t, message):
        return channel.requested


@dataclass(frozen=True)
class Protocol:
    """The arms' communication software: when they send (``send``), and whether their
    reference observer predicts each received estimate over its age (``predict``; otherwise it
    takes a message as one step old, the ideal-channel form) and relays the freshest reference
    sample where messages can be late (``relay``). Policies install theirs with
    :meth:`coop_marl.env.CoopArmsEnv.use_protocol`."""

    send: SendRule = EveryStep()
    predict: bool = False
    #: on a channel that can make messages late, relay the freshest reference sample instead of
    #: averaging estimates (:func:`coop_marl.comm.observer.relay`; ``qp_aware``); ``"always"``:
    #: on the ideal channel too
    relay: bool | str = False
    #: the oldest sample relayed [s]: an arm whose freshest is older averages instead
    relay_horizon: float = 5.0

    def describe(self) -> str:
        return (self.send.describe() + (", estimates predicted over their age" if self.predict else "")
                + (", the reference sample relayed" if self.relay else ""))
