"""A vector system's snapshot and its copies' views of it: the copies' snapshots joined into the
system's rows (:func:`join_snapshots`), and a copy's view of the system's, in its own indexing
(:func:`copy_view`), both field for field what the copy's own system makes."""

from __future__ import annotations

import numpy as np

from ..comm.channel import MESSAGE_BYTES, MESSAGE_VALUES
from ..sim.kinematics import KinematicState
from ..sim.world.distances import Proximity
from ..views.records import Snapshot

__all__ = ["copy_view", "join_snapshots"]

_STATE_FIELDS = ("q", "dq", "origins", "axes", "ee", "jacobian", "manipulability", "manipulability_gradient")
#: the Snapshot fields with one row per arm (sliced into a copy's view, joined from copies' snapshots)
_ARM_FIELDS = ("delta", "measured_delta", "received", "tracking_error", "min_distance", "estimate", "received_estimate",
               "age", "sent", "link_messages")


def join_snapshots(snaps: list[Snapshot], proximity: Proximity) -> Snapshot:
    """One snapshot of the copies' ``snaps`` (their arms in order, the reference per arm), their closest
    points joined as ``proximity``."""
    cat = np.concatenate
    states = [s.true for s in snaps]
    true = KinematicState(*(cat([getattr(s, f) for s in states]) for f in _STATE_FIELDS))
    measured = true
    if any(s.measured is not s.true for s in snaps):
        measured = KinematicState(*(cat([getattr(s.measured, f) for s in snaps]) for f in _STATE_FIELDS))
    arms = {f: cat([getattr(s, f) for s in snaps]) for f in _ARM_FIELDS}
    base = np.cumsum([0] + [len(s.rows) for s in snaps[:-1]])
    rows = cat([s.rows[:, :MESSAGE_VALUES] for s in snaps])
    row_of = cat([s.row_of + b for s, b in zip(snaps, base)])
    ideal = all(s.row_ages is None for s in snaps)
    row_ages = None if ideal else cat([np.zeros(len(s.rows), dtype=np.int64) if s.row_ages is None else s.row_ages for s in snaps])
    reference = cat([np.broadcast_to(s.reference, (len(s.delta), 3)) for s in snaps])
    velocity = cat([np.broadcast_to(s.reference_velocity, (len(s.delta), 3)) for s in snaps])
    rate = None
    if any(s.delta_rate is not None for s in snaps):
        rate = cat([np.zeros((len(s.delta), 3)) if s.delta_rate is None else s.delta_rate for s in snaps])
    collided = None
    if any(s.collided is not None for s in snaps):
        collided = cat([np.zeros(len(s.delta), dtype=np.int64) if s.collided is None else s.collided for s in snaps])
    return Snapshot(
        t=snaps[0].t, true=true, measured=measured, delta=arms["delta"], measured_delta=arms["measured_delta"],
        received=arms["received"], reference=reference, reference_velocity=velocity, tracking_error=arms["tracking_error"],
        proximity=proximity, min_distance=arms["min_distance"], estimate=arms["estimate"],
        received_estimate=arms["received_estimate"], rows=rows, row_of=row_of, row_ages=row_ages, age=arms["age"],
        sent=arms["sent"], link_messages=arms["link_messages"], delta_rate=rate, relay=None,
        message_bytes=MESSAGE_BYTES, collided=collided,
    )


def copy_view(snap: Snapshot, lo: int, hi: int, t: float, proximity: Proximity, parts) -> Snapshot:
    """The view of arms ``lo`` to ``hi`` of the system's ``snap`` at the copy's time ``t`` [s]:
    views of its rows, its closest points ``proximity`` and its messages ``parts``
    (:class:`~coop_marl.engine.messages.Parts`) in its own indexing."""
    true = KinematicState(*(getattr(snap.true, f)[lo:hi] for f in _STATE_FIELDS))
    measured = true if snap.measured is snap.true else KinematicState(*(getattr(snap.measured, f)[lo:hi] for f in _STATE_FIELDS))
    return Snapshot(
        t=t, true=true, measured=measured, delta=snap.delta[lo:hi], measured_delta=snap.measured_delta[lo:hi],
        received=snap.received[lo:hi], reference=snap.reference[lo], reference_velocity=snap.reference_velocity[lo],
        tracking_error=snap.tracking_error[lo:hi], proximity=proximity, min_distance=snap.min_distance[lo:hi],
        estimate=snap.estimate[lo:hi], received_estimate=snap.received_estimate[lo:hi], rows=parts.rows, row_of=parts.row_of,
        row_ages=parts.row_ages, age=parts.age, sent=snap.sent[lo:hi],
        link_messages=snap.link_messages[lo:hi], delta_rate=None if snap.delta_rate is None else snap.delta_rate[lo:hi],
        relay=None, message_bytes=MESSAGE_BYTES, collided=None if snap.collided is None else snap.collided[lo:hi],
    )
