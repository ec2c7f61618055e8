"""The messages of K copies' channels for one vector system: the ideal channel's steps of every
such copy at once (only the last message of a run is kept, as
:meth:`~coop_marl.comm.channel.Channel.hold_ideal_run` lets a caller hold it), the others' steps
through each copy's own :meth:`~coop_marl.comm.channel.Channel.transmit`."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..comm.channel import MESSAGE_VALUES

__all__ = ["CopyMessages", "Parts", "Sent"]


class Parts:
    """A copy's messages of one step in its own indexing: rows (R, w), the row of each slot
    (n, D), the rows' ages (None: the ideal channel's) and each slot's age (n, D)."""

    __slots__ = ("rows", "row_of", "row_ages", "age")

    def __init__(self, rows, row_of, row_ages, age):
        self.rows, self.row_of, self.row_ages, self.age = rows, row_of, row_ages, age


class _IdealRun:
    """Copy ``k``'s ideal-channel steps not yet written down, as its channel reads its record of
    them (step, message, steps since): held for every such copy at once, so that a step sets no
    per-copy record (the channel's ``write_down`` unpacks it when a reader needs it)."""

    __slots__ = ("messages", "k")

    def __init__(self, messages: CopyMessages, k: int):
        self.messages, self.k = messages, k

    def __iter__(self):
        return iter(self.messages.record(self.k))

    def __getitem__(self, i):
        return self.messages.record(self.k)[i]


class Sent(NamedTuple):
    """What the copies' channels carried in one step, in the system's rows."""

    broadcast: np.ndarray  # (N, 12) the messages as their receivers get them
    sent: np.ndarray  # (N,) bool
    link_messages: np.ndarray  # (N,) int
    collided: np.ndarray | None  # (N,) int, None: no copy's medium is crowded
    rows: np.ndarray
    row_of: np.ndarray
    row_ages: np.ndarray | None
    age: np.ndarray
    parts: list  # each copy's Parts (None: the ideal channel's, made when its view is asked for)
    late: set  # the copies that hold late messages


class CopyMessages:
    """The channel state of the copies of one system in force (events change it)."""

    def __init__(self):
        self.runs: list | None = None
        self.late: set = set()

    def tables(self, copies: list, offsets: np.ndarray, steps_now: np.ndarray) -> None:
        """What each copy's channel does from this step: the ideal channel's step, or its own."""
        self.offsets = offsets
        self.ideal_now = [c.channel.every_step and c.channel.ideal(c.schedule.link) and c.schedule.sigma <= 0 for c in copies]
        if self.runs is None or len(self.runs) != len(copies):
            self.runs = [_IdealRun(self, k) for k in range(len(copies))]
            self.run_step, self.run_count = np.zeros(len(copies), dtype=np.int64), np.zeros(len(copies), dtype=np.int64)
            self.run_message = None
        self.relaying = {k for k, c in enumerate(copies) if c.channel.protocol.relay
                         and (c.channel.protocol.relay == "always" or not c.channel.ideal(c.schedule.link))}
        self.wants = [c.channel.wants_rate for c in copies]

    def record(self, k: int) -> tuple:
        """Copy k's ideal-channel steps not yet written down: (its last step, that step's messages
        (n_k, 12), how many steps in a row)."""
        lo, hi = self.offsets[k], self.offsets[k + 1]
        return int(self.run_step[k]), self.run_message[lo:hi], int(self.run_count[k])

    def own_estimates(self) -> list[int]:
        """The copies whose estimates their own channel makes: it held late messages, or it relays."""
        return sorted(self.late | self.relaying)

    def transmit(self, copies: list, message: np.ndarray, rate: np.ndarray | None, steps: np.ndarray, active: np.ndarray,
                 degree: np.ndarray, slots: np.ndarray, no_age: np.ndarray, own: set, rngs) -> Sent:
        """Every copy's channel step of ``message`` (N, 12): the ideal ones' at once, the others' and
        those in ``own`` (their estimates made by their channel) copy by copy."""
        off, n = self.offsets, len(message)
        parts: list = [None] * len(copies)
        sent, link_messages = active.copy(), degree.copy()
        broadcast, collided, late, ideal = message, None, set(), []
        for k, c in enumerate(copies):
            if self.ideal_now[k] and k not in own:  # the ideal channel's step: only its last message is kept
                held = c.channel.hold_ideal_run(self.runs[k])
                if held is not None:  # its record so far was its own (or written down): the run goes on from it
                    self.run_count[k] = held
                ideal.append(k)
                continue
            lo, hi = off[k], off[k + 1]
            ch, sch = c.channel, c.schedule
            r = None if rate is None or not self.wants[k] else rate[lo:hi]
            tx = ch.transmit(message[lo:hi], r, c.steps, sch.link, sch.sigma, sch.active, rngs[k])
            if broadcast is message:
                broadcast = message.copy()
            broadcast[lo:hi] = tx.broadcast
            sent[lo:hi], link_messages[lo:hi] = tx.sent, tx.link_messages
            if tx.collided is not None:  # the copy's shared medium (the others' arms: none collided)
                if collided is None:
                    collided = np.zeros(n, dtype=np.int64)
                collided[lo:hi] = tx.collided
            if tx.row_ages is not None:
                parts[k] = Parts(tx.rows, tx.row_of, tx.row_ages, tx.age)
                late.add(k)
            else:  # an ideal step with the noise events' noise: rows by sender
                parts[k] = Parts(tx.rows, c.comm.slots, None, ch.no_age)
        if ideal:  # after every other copy's transmit (which writes down the record of a run that ends)
            self.run_count[ideal] += 1
            self.run_step[ideal] = steps[ideal]
            self.run_message = message
        self.late = late
        if not late:
            return Sent(broadcast, sent, link_messages, collided, broadcast, slots, None, no_age, parts, late)
        whole = [p if p is not None else Parts(broadcast[off[k]:off[k + 1]], copies[k].comm.slots, None, copies[k].channel.no_age)
                 for k, p in enumerate(parts)]
        base = np.cumsum([0] + [len(p.rows) for p in whole[:-1]])
        rows = np.concatenate([p.rows[:, :MESSAGE_VALUES] for p in whole])
        row_of = np.concatenate([p.row_of + b for p, b in zip(whole, base)])
        row_ages = np.concatenate([np.zeros(len(p.rows), dtype=np.int64) if p.row_ages is None else p.row_ages for p in whole])
        return Sent(broadcast, sent, link_messages, collided, rows, row_of, row_ages, np.concatenate([p.age for p in whole]),
                    whole, late)
