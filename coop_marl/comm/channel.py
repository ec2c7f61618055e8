"""The message channel between graph neighbours, one env step at a time (``docs/network.md``).

Every step each arm i may send one message m_i = (δ_i, r̂_i, v̂_i, â_i): its estimate of the
reference point and its reference observer's estimate (:mod:`coop_marl.comm.observer`), 12
numbers in [m], [m], [m/s], [m/s²], stamped with the step it was sent at. Each directed link
j → i of the graph carries j's messages to i through the scenario's channel
(:class:`~coop_marl.specs.ChannelSpec`, which ``delay`` and ``channel`` events change):

* **quantisation** — the values sent are rounded to multiples of ``quantum``;
* **rate limit** — an arm sends at most one message every ``period`` steps;
* **loss** — each message is lost on each link with probability ``loss``, independently;
* **delay and jitter** — message u reaches the link's receiver once ``t − u ≥ delay + J``,
  where J is drawn per message and link from 0..``jitter`` and ``delay`` is the one in force at
  step t (a receiving-side buffer: right after the delay grows, a link hands over an older
  message than the one it handed over before);
* **noise** — the ``noise`` events' Gaussian noise σ is added to what every receiver of an arm
  hears in the step (one draw per sender and step);
* **a shared medium** — a receiver hears at most ``capacity`` messages sent in one step: when
  more of its neighbours in force send in a step, all of their messages collide at it and are
  lost on those links (slotted ALOHA with multi-packet reception; no draw, so the loss and
  jitter draws are the same with or without it).

A receiver holds, per link, the newest message that has reached it, and knows its **age**
t − u [steps]. Whether an arm sends is the arms' protocol (:class:`~coop_marl.comm.protocol.Protocol`): every
step by default, or when a :class:`~coop_marl.comm.protocol.SendRule` says so (event-triggered, or a learned policy's send action).
At reset every arm's first message reaches every link at once (the handshake), so a receiver
always holds one. Randomness comes from the episode's generator, and only the channel's loss
and jitter draw from it: the ideal channel draws nothing and gives today's episodes bit for bit.

The load is counted as sent: per arm and step ``messages`` (0 or 1, one broadcast to its
neighbours) and ``link_messages`` (the copies its live links carried), and per directed link
the messages put on it since reset (:attr:`Channel.link_messages`). Collisions are counted at
the receiver: per arm and step the messages that collided there (``Transmission.collided``), and
per directed link since reset (:attr:`Channel.link_collisions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.kernels import numba
from ..specs import ChannelSpec
from . import observer
from .protocol import EveryStep, Protocol, Silent

__all__ = ["MESSAGE_BYTES", "MESSAGE_VALUES", "RELAY_BYTES", "Channel", "Relay", "Transmission"]

#: numbers in one message: δ_i, then the observer's r̂_i, v̂_i, â_i
MESSAGE_VALUES = 12
#: bytes of one message on a link: a 32-bit send stamp and twelve float64 values
MESSAGE_BYTES = 4 + 8 * MESSAGE_VALUES
#: the relay's bytes in a ``qp_aware`` message on a channel that can make it late: the higher
#: derivative rows (float64) and the sample's 32-bit step (:func:`coop_marl.comm.observer.relay`)
RELAY_BYTES = 4 + 8 * 3 * observer.HIGH
#: the columns the channel keeps per message: the 12 values and the relay's 7
WIDTH = MESSAGE_VALUES + observer.RELAY_VALUES


@dataclass(slots=True, eq=False)
class Relay:
    """The relay's state after a step (``qp_aware`` on a channel that can make messages late):
    ``high`` (N, HIGH, 3) the rows above the acceleration of every arm's estimate (jerk, snap,
    …), ``sample`` (N,) int the step + 1 of the sample it carries (0: none), and ``source``
    what an informed arm measured, with its history (:func:`~coop_marl.comm.observer.differences`)."""

    high: np.ndarray
    sample: np.ndarray
    source: tuple


@dataclass(slots=True, eq=False)
class Transmission:
    """What one step's messages did. ``rows`` (R, 12) the messages the arms hold and ``row_of``
    (N, D) the row each neighbour slot holds: on the ideal channel one row per sender (every
    link holds its sender's message of the step, ``row_ages`` None), else one row per directed
    link of the topology, in force or not, and a last row of zeros for unused slots, with
    ``row_ages`` (R,) [steps]. ``age`` (N, D) the age of what each slot holds (unused slots hold
    no message: read them through the slot mask); ``broadcast`` (N, 12) every arm's message as
    an all-to-all listener hears it (the scheduled delay and noise only: the centralised
    baseline's view); ``sent`` (N,) who sent; ``link_messages`` (N,) the copies each arm's live
    links carried; ``collided`` (N,) int the messages that collided at each arm (None: the
    channel in force has no capacity limit, so none can)."""

    rows: np.ndarray
    row_of: np.ndarray
    row_ages: np.ndarray | None
    age: np.ndarray
    broadcast: np.ndarray
    sent: np.ndarray
    link_messages: np.ndarray
    collided: np.ndarray | None = None


class Channel:
    """The messages of one env: a window of what was sent, each link's latest message and its
    age, the load, and the observer update fed by them.

    Args:
        num_arms: N.
        links: the graph's undirected links (i, j); each is two directed links.
        channels: every :class:`~coop_marl.specs.ChannelSpec` the scenario can put in force (the
            window kept is the longest delay + jitter among them).
        dt: the control period [s] (the event-triggered rule's prediction).
    """

    def __init__(self, num_arms: int, links, channels, dt: float):
        n = self.num_arms = num_arms
        self.dt = dt
        self.window = 1 + max(c.delay + c.jitter for c in channels)
        directed = [(i, j) for a, b in links for (i, j) in ((a, b), (b, a))]  # (receiver, sender)
        self.link_ends = np.array(directed, dtype=np.int64).reshape(-1, 2)
        # the directed link of (receiver i, sender j): key i·N + j, sorted for a binary search (no N×N table)
        keys = self.link_ends[:, 0] * n + self.link_ends[:, 1]
        self._key_order = np.argsort(keys, kind="stable")
        self._keys = keys[self._key_order]
        self.protocol = Protocol()
        #: (N,) bool: the arms a learned policy asked to send this step (:class:`~coop_marl.comm.protocol.Requested`)
        self.requested = np.zeros(n, dtype=bool)
        self.everyone, self.no_one = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
        self.everyone.flags.writeable = self.no_one.flags.writeable = False
        self.reset()

    # --- state --------------------------------------------------------------------------------
    def reset(self) -> None:
        n, h, num_links = self.num_arms, self.window, len(self.link_ends)
        self.values = np.zeros((h, n, WIDTH))  # the window of messages, by step % window (the relay's columns 0 unless relaying)
        self.was_sent = np.zeros((h, n), dtype=bool)
        self.jitter = np.zeros((h, num_links), dtype=np.int64)  # per message and link; −1: lost
        self.box = np.zeros((num_links, WIDTH))  # each link's latest message
        self.box_step = np.zeros(num_links, dtype=np.int64)
        self.last_sent = np.zeros((n, MESSAGE_VALUES))  # each arm's last message (its 12 values) and its step
        self.last_step = np.zeros(n, dtype=np.int64)
        self.last_rate = np.zeros((n, 3))  # δ̇_i when the arm last sent (kept by the sender)
        self._link_messages = np.zeros(num_links, dtype=np.int64)
        self.link_collisions = np.zeros(num_links, dtype=np.int64)  # per directed link, since reset
        self._fast: tuple | None = None  # (step, message, steps since) of the ideal channel's steps not yet written down
        self.link = ChannelSpec()  # the channel in force at the last step
        #: (N,) each arm's factor on the event-triggered threshold (1: the rule's own; a learned
        #: gate sets it every step, ``coop_marl.learning.wrappers.GateAdapter``)
        self.gate = np.ones(n)

    @property
    def link_messages(self) -> np.ndarray:
        """(L,) the messages put on each directed link since reset (``link_ends[e]`` = (receiver, sender)),
        those that collided at the receiver too (:attr:`link_collisions` counts them)."""
        self.write_down()
        return self._link_messages

    def write_down(self) -> None:
        """The ideal channel's fast steps keep only the last message: write the state they stand
        for (each link's latest message, every arm's last message, the load) before anything
        else reads it."""
        if self._fast is None:
            return
        t, message, steps = self._fast
        self._fast = None
        slot, w = t % self.window, message.shape[1]
        self.values[slot, :, :w] = message
        self.values[slot, :, w:] = 0.0  # no relay sample in a message without one
        self.was_sent[slot] = True
        self.jitter[slot] = 0
        self.box[:, :w] = message[self.link_ends[:, 1]]
        self.box_step[:] = t
        self.last_sent[:] = message[:, :MESSAGE_VALUES]
        self.last_step[:] = t
        self._link_messages += steps * self._live_links

    def hold_ideal_run(self, run) -> int | None:
        """Let ``run`` hold this channel's ideal-channel steps not yet written down from now on:
        a record that reads as (last step, its message, steps in a row), kept by a caller that
        steps many channels' ideal links at once (:class:`~coop_marl.engine.VectorSystem`) and
        counts on from the returned steps held so far (0: written down). ``None``: ``run`` holds
        them already."""
        found = self._fast
        if found is run:
            return None
        self._fast = run
        return 0 if found is None else int(found[2])

    def save(self) -> tuple:
        self.write_down()
        return tuple(a.copy() for a in (self.values, self.was_sent, self.jitter, self.box, self.box_step, self.last_sent,
                                        self.last_step, self.last_rate, self._link_messages, self.requested, self.gate,
                                        self.link_collisions))

    def restore(self, token: tuple) -> None:
        self._fast = None
        (self.values, self.was_sent, self.jitter, self.box, self.box_step, self.last_sent, self.last_step, self.last_rate,
         self._link_messages, self.requested, self.gate, self.link_collisions) = (a.copy() for a in token)

    def use_tables(self, tables) -> None:
        """The communication state in force (:class:`~coop_marl.views.records.NeighbourTables`):
        whom each arm hears, and ``slot_links`` (N, D), the directed link of each neighbour slot
        (−1 where unused)."""
        self.write_down()  # the load so far was carried by the links in force until now
        self.tables = tables
        links = self.link_of(np.arange(self.num_arms)[:, None], tables.slots)
        self.slot_links = np.where(tables.slot_mask, links, -1)
        self.slot_rows = np.where(tables.slot_mask, links, len(self.link_ends))  # unused slots: the row of zeros
        self._live_links = np.bincount(self.slot_links[tables.slot_mask], minlength=len(self.link_ends))
        self.degree = tables.slot_mask.sum(axis=1)
        self.no_age = np.zeros(tables.slots.shape, dtype=np.int64)
        self.no_age.flags.writeable = False

    def link_of(self, receiver, sender) -> np.ndarray:
        """The directed link index of each (``receiver``, ``sender``) pair (arrays that broadcast);
        −1 where the graph has no such link."""
        key = np.asarray(receiver, dtype=np.int64) * self.num_arms + np.asarray(sender, dtype=np.int64)
        if not len(self._keys):
            return np.full(key.shape, -1, dtype=np.int64)
        at = np.minimum(np.searchsorted(self._keys, key), len(self._keys) - 1)
        return np.where(self._keys[at] == key, self._key_order[at], -1)

    # --- one step -----------------------------------------------------------------------------
    def ideal(self, link: ChannelSpec) -> bool:
        """Whether ``link`` in force with every message one step old is the ideal channel (no
        message can be late: the window holds one step, no loss, rate limit or quantum, and no
        receiver in force has more neighbours than the medium's capacity, so none can collide)."""
        return (self.window == 1 and link.period == 1 and link.loss == 0 and link.quantum == 0
                and not self.crowded(link))

    def crowded(self, link: ChannelSpec) -> bool:
        """Whether messages can collide on ``link``: some receiver in force has more neighbours
        than its capacity."""
        return link.capacity is not None and len(self.degree) > 0 and int(self.degree.max()) > link.capacity

    def estimates(self, mode: str, prev, gain: float, dt: float, informed: np.ndarray, active: np.ndarray,
                  delta: np.ndarray, r_d: np.ndarray, v_d: np.ndarray, link: ChannelSpec | None = None,
                  t: int = 0) -> tuple[np.ndarray, Relay | None]:
        """(N, 3, 3) reference estimates (r̂, v̂, â) of every arm after step ``t``, and the relay's
        state (None unless the protocol relays and ``link``, the channel in force, is not ideal):
        ``"reset"`` starts them afresh (informed arms at the truth), ``"step"`` advances them one
        period from what each arm held in the previous snapshot ``prev`` (predicted over each
        message's age when the protocol says so; relayed, :func:`~coop_marl.comm.observer.relay`,
        when it relays), ``"hold"`` keeps ``prev``'s."""
        if mode == "hold":
            return prev.estimate, prev.relay
        relaying = bool(self.protocol.relay) and link is not None and (self.protocol.relay == "always" or not self.ideal(link))
        if mode == "reset":
            est = observer.initial_estimate(delta)
            est[informed] = np.stack([r_d, v_d, np.zeros(3)])
            start = observer.differences(np.stack([r_d, v_d, np.zeros(3)]), None, dt)
            return est, (self._start_relay(est, informed, start, t) if relaying else None)
        # the links in force now, holding what they held then (rows by sender on the ideal channel)
        if prev.row_ages is None:
            index, ages, heard = self.tables.slots, None, prev.received_estimate  # the rows' estimates, by sender
        else:
            index, ages = self.slot_rows, (prev.row_ages if self.protocol.predict else None)
            heard = prev.rows[:, 3:MESSAGE_VALUES].reshape(len(prev.rows), 3, 3)
        accel = (v_d - prev.reference_velocity) / dt
        est = observer.advance(prev.estimate, heard, index, ages, self.tables.slot_mask, gain, dt, informed, active, delta, r_d, v_d,
                               accel)
        if not relaying:
            return est, None
        last = prev.relay
        source = observer.differences(np.stack([r_d, v_d, accel]), None if last is None else last.source, dt)
        if last is None or prev.row_ages is None:  # the messages held are of an ideal step: no samples in them
            return est, self._start_relay(est, informed, source, t)
        est, high, sample = observer.relay(prev.estimate, last.high, last.sample, prev.rows, self.slot_rows, prev.row_ages,
                                           self.tables.slot_mask, dt, t, informed, active, delta, source[0],
                                           self.protocol.relay_horizon / dt, est)
        return est, Relay(high, sample, source)

    @staticmethod
    def _start_relay(est, informed, source, t) -> Relay:
        """The relay's first state: only the informed arms hold a sample (their measurement)."""
        high = np.zeros((len(est), observer.HIGH, 3))
        high[informed] = source[0][3:]
        sample = np.where(informed, t + 1, 0).astype(np.int64)
        return Relay(high, sample, source)

    @property
    def protocol(self) -> Protocol:
        """The arms' protocol in force; ``wants_rate``: whether its send rule reads the arms' own
        δ̇ (the event-triggered rule does)."""
        return self._protocol

    @protocol.setter
    def protocol(self, protocol: Protocol) -> None:
        self._protocol = protocol
        self.wants_rate = not isinstance(protocol.send, (EveryStep, Silent))  # (Requested: for the send mode's drift)
        self.every_step = type(protocol.send) is EveryStep

    def prediction_error(self, t: int, message: np.ndarray, horizon: float = 0.0, deadband: float = 0.0) -> np.ndarray:
        """(N,) how far each arm's message has moved from the receivers' prediction of its last
        one (:class:`~coop_marl.comm.protocol.EventTriggered`) [m]: the largest coordinate of
        δ_i − δ̂, r̂_i − r̂ and ``horizon`` · (v̂_i − v̂), with δ̂ = δ_u + τ δ̇_u + ½ τ² â_u,
        r̂ = r̂_u + τ v̂_u + ½ τ² â_u, v̂ = v̂_u + τ â_u and τ = (t − u) dt. δ̇_u is the arm's own
        velocity when it sent (it knows it; the receivers predict with v̂). ``deadband``: each
        coordinate's first ``deadband`` of difference does not count (a quantised channel's
        quantum: what rounding alone moves)."""
        last = self.last_sent
        tau = ((t - self.last_step) * self.dt)[:, None]
        curve = (0.5 * tau * tau) * last[:, 9:12]
        err = np.abs(message[:, 0:3] - (last[:, 0:3] + tau * self.last_rate + curve)).max(axis=1)
        np.maximum(err, np.abs(message[:, 3:6] - (last[:, 3:6] + tau * last[:, 6:9] + curve)).max(axis=1), out=err)
        if deadband > 0:
            err = np.maximum(err - deadband, 0.0)
        if horizon > 0:
            dv = np.abs(message[:, 6:9] - (last[:, 6:9] + tau * last[:, 9:12])).max(axis=1)
            np.maximum(err, horizon * (np.maximum(dv - deadband, 0.0) if deadband > 0 else dv), out=err)
        return err

    def unheard(self, t: int) -> np.ndarray:
        """(N,) bool: whether some receiver in force of each arm holds an older message than the
        arm's last one although that one has had time to arrive (``t`` − its step > the delay and
        jitter of the channel in force): it was lost on that link. The sender knows it as a link
        layer's acknowledgements tell it (the receiver's age of its message, ``docs/network.md``)."""
        self.write_down()
        link = self.link
        late = t - self.last_step > link.delay + link.jitter
        if not late.any():
            return self.no_one
        used = self.slot_links[self.tables.slot_mask]  # the directed links in force
        senders = self.link_ends[used, 1]
        missed = self.box_step[used] < self.last_step[senders]
        out = np.zeros(self.num_arms, dtype=bool)
        out[senders[missed]] = True
        return out & late

    def transmit(self, message: np.ndarray, rate: np.ndarray, t: int, link: ChannelSpec, sigma: float, active: np.ndarray,
                 rng: np.random.Generator) -> Transmission:
        """Send step ``t``'s messages ``message`` (N, 12) over the channel ``link`` in force (with
        the noise ``sigma`` of the noise events) and return what every arm holds now. ``rate``
        (N, 3) or None: each arm's δ̇_i [m/s], which it keeps with its last message (not sent;
        only an event-triggered rule reads it)."""
        if self.every_step and t > 0 and self.ideal(link) and message.shape[1] == MESSAGE_VALUES:
            return self._ideal(message, t, sigma, active, rng)
        self.write_down()
        self.link = link  # the channel in force (a send rule reads it)
        if link.quantum > 0:  # every value, not the relay's sample step (a stamp)
            message = message.copy()
            message[:, :observer.SAMPLE] = np.round(message[:, :observer.SAMPLE] / link.quantum) * link.quantum
        h, w = self.window, message.shape[1]
        slot = t % h
        collided = None
        if t == 0:  # the handshake: every arm's first message reaches every link at once
            sent = self.everyone
            self.box[:, :w] = message[self.link_ends[:, 1]]
            self.box_step[:] = 0
            self.jitter[slot] = 0
        else:
            sent = self.protocol.send.wants(self, t, message)
            if link.period > 1:
                sent = sent & (t - self.last_step >= link.period)
            jitter = self.jitter[slot]
            if link.jitter:
                jitter[:] = rng.integers(0, link.jitter + 1, size=len(jitter))
            else:
                jitter[:] = 0
            if link.loss > 0:
                jitter[rng.random(len(jitter)) < link.loss] = -1
            if self.crowded(link):
                collided = self._collide(sent & active, link.capacity, jitter)
        self.values[slot, :, :w] = message
        self.values[slot, :, w:] = 0.0  # no relay sample in a message without one
        self.was_sent[slot] = sent
        if sent is self.everyone:
            self.last_sent[:] = message[:, :MESSAGE_VALUES]
            self.last_step[:] = t
            if rate is not None:
                self.last_rate[:] = rate
        else:
            self.last_sent[sent] = message[sent, :MESSAGE_VALUES]
            self.last_step[sent] = t
            if rate is not None:
                self.last_rate[sent] = rate[sent]
        num_links = len(self.link_ends)
        link_heard = np.zeros((num_links + 1, w))  # the last row stands for unused slots (−1)
        link_age = np.zeros(num_links + 1, dtype=np.int64)
        _deliver(t, h, link.delay, self.values, self.was_sent, self.jitter, self.link_ends, self.box, self.box_step,
                 link_heard, link_age)
        # all-to-all listeners (qp_central): the message of step t − delay (the oldest kept before then)
        broadcast = self.values[max(0, t - link.delay) % h, :, :MESSAGE_VALUES].copy()
        if sigma > 0:
            noise = rng.normal(0.0, sigma, broadcast.shape)
            broadcast += noise
            link_heard[:num_links, :MESSAGE_VALUES] += noise[self.link_ends[:, 1]]
        sent = sent & active
        tables, slot_links = self.tables, self.slot_links
        if t > 0:
            _count(sent, tables.slots, slot_links, tables.slot_mask, self._link_messages)
        return Transmission(link_heard, self.slot_rows, link_age, link_age[self.slot_rows], broadcast, sent, sent * self.degree,
                            collided)

    def _collide(self, sending: np.ndarray, capacity: int, jitter: np.ndarray) -> np.ndarray:
        """The shared medium of one step: every receiver in force that more than ``capacity`` of
        its neighbours send to loses all of their messages (``jitter`` −1 on those links); the
        (N,) count of messages that collided at each receiver. Sends are counted before loss (a
        message lost on its link still took the medium)."""
        tables = self.tables
        hearing = tables.slot_mask & sending[tables.slots]
        count = hearing.sum(axis=1)
        over = count > capacity
        if not over.any():
            return np.zeros(self.num_arms, dtype=np.int64)
        links = self.slot_links[hearing & over[:, None]]  # (each directed link at most once)
        jitter[links] = -1
        self.link_collisions[links] += 1
        return np.where(over, count, 0).astype(np.int64)

    def _ideal(self, message, t, sigma, active, rng) -> Transmission:
        """The ideal channel with every arm sending: each link holds its sender's message of this
        step (with the noise events' noise), age 0. Nothing but this step's message is kept
        (:meth:`write_down` writes the rest when a non-ideal step or a reader needs it)."""
        steps = 1 if self._fast is None else self._fast[2] + 1
        self._fast = (t, message, steps)
        broadcast = message
        if sigma > 0:
            broadcast = message + rng.normal(0.0, sigma, message.shape)
        return Transmission(broadcast, self.tables.slots, None, self.no_age, broadcast, active.copy(), self.degree)


def _deliver_loop(t, window, delay, values, was_sent, jitter, link_ends, box, box_step, heard, age):
    """Every directed link e (receiver, sender j): hand over the newest message that has reached
    e by step t (else keep e's latest), and its age."""
    for e in range(link_ends.shape[0]):
        j = link_ends[e, 1]
        found = -1
        back = 0
        while back < window and back <= t:
            u = t - back
            s = u % window
            if was_sent[s, j]:
                lag = jitter[s, e]
                if lag >= 0 and back >= delay + lag:
                    found = u
                    break
            back += 1
        if found >= 0:
            s = found % window
            for a in range(values.shape[2]):
                box[e, a] = values[s, j, a]
            box_step[e] = found
        for a in range(heard.shape[1]):  # (the message's width: the relay's columns only when it relays)
            heard[e, a] = box[e, a]
        age[e] = t - box_step[e]


def _count_loop(sent, slots, slot_links, mask, link_messages):
    """Add this step's messages to the count of every link in force that carried one."""
    n, width = slots.shape
    for i in range(n):
        for k in range(width):
            if mask[i, k] and sent[slots[i, k]]:
                link_messages[slot_links[i, k]] += 1


_deliver = numba.njit(cache=True, nogil=True)(_deliver_loop) if numba is not None else _deliver_loop
_count = numba.njit(cache=True, nogil=True)(_count_loop) if numba is not None else _count_loop
