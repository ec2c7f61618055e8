"""One step's numbers per arm, the record every caller reads (``docs/environment.md``, "Infos").

:class:`StepRecord` holds the info keys of a step as arrays over a system's arms. The
PettingZoo env makes its per-agent info dicts from it (:meth:`StepRecord.infos`), the vector env
its SB3 info list (:meth:`StepRecord.columns`), and the board's metrics read the same keys. The
safe-RL cost is defined once, in :func:`constraint_cost`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["INFO_KEYS", "StepRecord", "constraint_cost"]

#: an arm's info keys of a step, in the order the env writes them
INFO_KEYS = ("tracking_error", "manipulability", "min_obstacle_distance", "joint_limit_violation", "velocity_limit_violation",
             "collision", "cost", "messages_sent", "link_messages", "bytes_sent", "messages_collided")


def constraint_cost(joint_violation: bool, vel_violation: bool, min_distance: float, d_safe: float) -> float:
    """The safe-RL cost of one arm's step (Safety-Gymnasium's convention): one per constraint it
    broke, a joint-angle limit, a joint-velocity limit, or closer than ``d_safe`` [m] to an
    obstacle or another arm (``d_safe`` itself is safe)."""
    return float(joint_violation + vel_violation + (min_distance < d_safe))


@dataclass(slots=True, eq=False)  # (not frozen: a frozen dataclass takes several times as long to make, once a step)
class StepRecord:
    """The info numbers of one step, as (N,) arrays over a system's arms (``docs/environment.md``);
    the cost and the load columns are made when :meth:`columns` asks for them."""

    tracking_error: np.ndarray  # [m]
    manipulability: np.ndarray
    min_obstacle_distance: np.ndarray  # [m], inf when nothing is within the influence distance
    joint_limit_violation: np.ndarray  # bool
    velocity_limit_violation: np.ndarray  # bool
    collision: np.ndarray  # bool
    d_safe: float  # [m], the distance below which the cost counts an intrusion
    sent: np.ndarray  # bool: the arm's message of this step
    link_messages: np.ndarray  # int: its copies over the arm's live links
    message_bytes: int  # the bytes of one message
    messages_collided: np.ndarray | None = None  # int: the messages that collided at the arm (None: none, no capacity limit)

    @classmethod
    def of(cls, snap, d_safe: float, joint_violation: np.ndarray, vel_violation: np.ndarray,
           collision: np.ndarray) -> StepRecord:
        """The record of a :class:`~coop_marl.views.records.Snapshot` with the step's limit flags and collisions."""
        return cls(snap.tracking_error, snap.true.manipulability, snap.min_distance, joint_violation, vel_violation, collision,
                   d_safe, snap.sent, snap.link_messages, snap.message_bytes, snap.collided)

    def columns(self, load: tuple[list, list, list] | None = None) -> list[list]:
        """The record as Python lists, one per key of :data:`INFO_KEYS` (``load``: the messages,
        link copies and bytes as lists already made, which an ideal channel keeps while its links do)."""
        jv, vv, d = self.joint_limit_violation.tolist(), self.velocity_limit_violation.tolist(), self.min_obstacle_distance.tolist()
        d_safe = self.d_safe
        cost = [constraint_cost(j, v, x, d_safe) for j, v, x in zip(jv, vv, d)]
        if load is None:
            load = (self.sent.astype(np.int64).tolist(), self.link_messages.tolist(),
                    (self.link_messages * self.message_bytes).tolist())
        collided = self.messages_collided
        return [self.tracking_error.tolist(), self.manipulability.tolist(), d, jv, vv, self.collision.tolist(), cost, *load,
                [0] * len(cost) if collided is None else collided.tolist()]

    def infos(self, agents: list[str], load: tuple[list, list, list] | None = None) -> dict[str, dict[str, Any]]:
        """Every agent's info dict, ``agents[i]`` of arm i (fresh dicts, the caller's to extend)."""
        return {  # (a dict display: several times faster than dict(zip(INFO_KEYS, row)))
            a: {"tracking_error": e, "manipulability": mu, "min_obstacle_distance": d, "joint_limit_violation": jv,
                "velocity_limit_violation": vv, "collision": c, "cost": x, "messages_sent": sent, "link_messages": links,
                "bytes_sent": size, "messages_collided": lost}
            for a, e, mu, d, jv, vv, c, x, sent, links, size, lost in zip(agents, *self.columns(load))
        }
