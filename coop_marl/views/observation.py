"""The flat per-agent observation (``docs/environment.md``): its named layout and its assembly from a step's
:class:`~coop_marl.views.records.Snapshot`, for every arm at once.

The compiled kernel (:func:`obs_kernel`, here) fills the rows when numba is there;
:func:`assemble_numpy` is its reference.
"""

from __future__ import annotations

import numpy as np

from ..sim import kernels
from .records import NeighbourTables, Snapshot

__all__ = ["DEFAULT_SLOTS", "assemble", "bounds", "rows", "assemble_numpy", "consensus_error", "fill_estimates_numpy", "kernel_offsets", "layout", "nearest_obstacle", "slots_for", "template"]

#: neighbour slots of a scenario that leaves ``neighbor_slots`` out (more if its graph needs them)
DEFAULT_SLOTS = 6


# --- the compiled fill of the rows --------------------------------------------------------------
def _estimate_columns(out, offs, est, rows, index, own, mask):
    """The observer's columns (``offs[9:13]``): own r̂_i − δ_i and v̂_i, neighbours' r̂_j − r̂_i and v̂_j − v̂_i."""
    o_err, o_vel, o_nbr, o_nvel = offs[9], offs[10], offs[11], offs[12]
    n, width = mask.shape
    for i in range(n):
        for a in range(3):
            out[i, o_err + a] = est[i, 0, a] - own[i, a]
            out[i, o_vel + a] = est[i, 1, a]
        for k in range(width):
            if mask[i, k]:
                r = index[i, k]
                for a in range(3):
                    out[i, o_nbr + 3 * k + a] = rows[r, 3 + a] - est[i, 0, a]
                    out[i, o_nvel + 3 * k + a] = rows[r, 6 + a] - est[i, 1, a]


if kernels.AVAILABLE:  # compiled before the kernel that calls it
    estimate_columns = kernels.numba.njit(cache=True, nogil=True)(_estimate_columns)
else:  # pragma: no cover
    estimate_columns = None


def _obs_kernel(out, offs, q, dq, lower, upper, mu, own, rows, index, inv_w, rho, ref, ref_vel, nbr_mask, est):
    """Fill the observation rows (see ``CoopArmsEnv.obs_layout``) except the constant columns
    (ρ, neighbour mask) and the nearest-obstacle ones, which the caller sets. ``rows`` holds the
    messages (R, 12) and ``index`` (N, D) the row each neighbour slot reads
    (:class:`~coop_marl.views.records.Snapshot`); ``inv_w`` and ``rho`` are the
    (N, 1) columns of :class:`~coop_marl.views.records.NeighbourTables`."""
    n, m = q.shape
    o_q, o_dq, o_lo, o_hi, o_mu, o_ce, o_re, o_rv, o_nd = offs[0], offs[1], offs[2], offs[3], offs[4], offs[5], offs[6], offs[7], offs[8]
    d = nbr_mask.shape[1]
    per_arm = ref.shape[0] > 1
    for i in range(n):
        ri = i if per_arm else 0
        for k in range(m):
            out[i, o_q + k] = q[i, k]
            out[i, o_dq + k] = dq[i, k]
            out[i, o_lo + k] = q[i, k] - lower[k]
            out[i, o_hi + k] = upper[k] - q[i, k]
        out[i, o_mu] = mu[i]
        for a in range(3):
            total = own[i, a] + rho[i, 0] * ref[ri, a]
            for s in range(d):
                if nbr_mask[i, s]:
                    total += rows[index[i, s], a]
            out[i, o_ce + a] = total * inv_w[i, 0] - own[i, a]
            out[i, o_re + a] = rho[i, 0] * (ref[ri, a] - own[i, a])
            out[i, o_rv + a] = rho[i, 0] * ref_vel[ri, a]
        for s in range(d):
            if nbr_mask[i, s]:
                r = index[i, s]
                for a in range(3):
                    out[i, o_nd + 3 * s + a] = rows[r, a] - own[i, a]
    estimate_columns(out, offs, est, rows, index, own, nbr_mask)


if kernels.AVAILABLE:
    obs_kernel = kernels.numba.njit(cache=True, nogil=True)(_obs_kernel)
else:  # pragma: no cover
    obs_kernel = None


def slots_for(neighbor_slots: int | None, max_degree: int) -> int:
    """The observation's neighbour slots: the scenario's ``neighbor_slots``, or by default
    :data:`DEFAULT_SLOTS` widened to the graph's largest degree."""
    return neighbor_slots if neighbor_slots is not None else max(DEFAULT_SLOTS, max_degree)


# Fields the kernel fills, in the order of its offsets argument.
_KERNEL_FIELDS = ("q", "dq", "lower_margin", "upper_margin", "manipulability", "consensus_error",
                  "reference_error", "reference_velocity", "neighbor_delta",
                  "estimate_error", "estimate_velocity", "neighbor_estimate", "neighbor_estimate_velocity")


def layout(dof: int, slots: int, send: bool = False) -> dict[str, slice]:
    """Name → slice of the flat observation for an arm of ``dof`` joints and ``slots``
    neighbour slots.

    Own state: ``q``, ``dq`` [rad, rad/s], margins to the angle limits, μ; ``consensus_error``
    the right side of eq. (1) over c0 [m]; ``rho`` and, if informed, ``reference_error``
    (r_d − δ_i) and ``reference_velocity``; ``estimate_error`` (r̂_i − δ_i) and
    ``estimate_velocity`` (v̂_i), the arm's reference observer. Per neighbour slot (``neighbor_mask``
    1 where used): ``neighbor_delta`` (δ_j − δ_i), ``neighbor_estimate`` (r̂_j − r̂_i) and
    ``neighbor_estimate_velocity`` (v̂_j − v̂_i), as received. Nearest obstacle: distance
    (d_influence when none) and unit direction. ``send`` (the env's ``action_mode="send"``):
    then ``neighbor_age``, each slot's message age [steps], ``since_sent``, the steps since
    the arm's own last message, and ``message_drift``, log10(1 + e / 10 µm) with e [m] how far
    the arm's message has moved from what its receivers predict of its last one (the
    event-triggered rule's test, :meth:`~coop_marl.comm.channel.Channel.prediction_error`; 0
    on a step it sent) (``docs/network.md``).
    """
    sizes = [
        ("q", dof), ("dq", dof), ("lower_margin", dof), ("upper_margin", dof), ("manipulability", 1),
        ("consensus_error", 3), ("rho", 1), ("reference_error", 3), ("reference_velocity", 3),
        ("estimate_error", 3), ("estimate_velocity", 3),
        ("neighbor_mask", slots), ("neighbor_delta", 3 * slots),
        ("neighbor_estimate", 3 * slots), ("neighbor_estimate_velocity", 3 * slots),
        ("obstacle_distance", 1), ("obstacle_direction", 3),
    ]
    if send:
        sizes += [("neighbor_age", slots), ("since_sent", 1), ("message_drift", 1)]
    out, start = {}, 0
    for name, size in sizes:
        out[name] = slice(start, start + size)
        start += size
    return out


def template(lay: dict[str, slice], tables: NeighbourTables, d_influence: float) -> np.ndarray:
    """(N, dim) observations with the columns that stay constant while the communication state
    does: ρ, the neighbour mask, and the "no obstacle" distance."""
    n, dim = len(tables.rho), max(s.stop for s in lay.values())
    t = np.zeros((n, dim), dtype=np.float32)
    t[:, lay["rho"]] = tables.rho[:, None]
    t[:, lay["neighbor_mask"]] = tables.slot_mask
    t[:, lay["obstacle_distance"]] = d_influence
    return t


def consensus_error(snap: Snapshot, tables: NeighbourTables) -> np.ndarray:
    """(N, 3) right side of eq. (1) divided by c0, from the messages each arm holds."""
    own = snap.measured_delta
    # A_ii δ_i is the arm's own current δ; the other terms are messages.
    total = (snap.heard[:, :, :3] * tables.slot_mask[:, :, None]).sum(axis=1) + own + tables.rho_col * snap.reference
    return total * tables.inv_weight - own


def kernel_offsets(lay: dict[str, slice]) -> np.ndarray:
    """Where the compiled kernel writes each of its fields (computed once per layout)."""
    return np.array([lay[k].start for k in _KERNEL_FIELDS], dtype=np.int64)


def assemble(tmpl: np.ndarray, lay: dict[str, slice], offsets: np.ndarray, snap: Snapshot,
             tables: NeighbourTables, lower: np.ndarray, upper: np.ndarray, d_influence: float) -> np.ndarray:
    """(N, dim) float32 observations of every arm for this step (``offsets``: :func:`kernel_offsets`)."""
    out = tmpl.copy()  # rho and neighbour mask are already in place
    if kernels.AVAILABLE:
        meas = snap.measured
        obs_kernel(
            out, offsets, meas.q, meas.dq, lower, upper, meas.manipulability, snap.measured_delta, snap.rows,
            snap.row_of, tables.inv_weight, tables.rho_col, snap.reference.reshape(-1, 3), snap.reference_velocity.reshape(-1, 3),
            tables.slot_mask, snap.estimate,
        )
    else:
        assemble_numpy(out, lay, snap, tables, lower, upper)
        fill_estimates_numpy(out, lay, snap, tables)
    if len(snap.proximity):
        dist, direction = nearest_obstacle(snap, d_influence)
        out[:, lay["obstacle_distance"]] = dist[:, None]
        out[:, lay["obstacle_direction"]] = direction
    return out


def assemble_numpy(out: np.ndarray, lay: dict[str, slice], snap: Snapshot, tables: NeighbourTables,
                   lower: np.ndarray, upper: np.ndarray) -> None:
    """The numpy reference of the compiled observation kernel (fills ``out`` in place)."""
    n, meas = len(out), snap.measured
    out[:, lay["q"]] = meas.q
    out[:, lay["dq"]] = meas.dq
    out[:, lay["lower_margin"]] = meas.q - lower
    out[:, lay["upper_margin"]] = upper - meas.q
    out[:, lay["manipulability"]] = meas.manipulability[:, None]
    out[:, lay["consensus_error"]] = consensus_error(snap, tables)
    out[:, lay["reference_error"]] = tables.rho_col * (snap.reference - snap.measured_delta)
    out[:, lay["reference_velocity"]] = tables.rho_col * snap.reference_velocity
    rel = snap.heard[:, :, :3] - snap.measured_delta[:, None]
    out[:, lay["neighbor_delta"]] = (rel * tables.slot_mask[..., None]).reshape(n, -1)


def fill_estimates_numpy(out: np.ndarray, lay: dict[str, slice], snap: Snapshot, tables: NeighbourTables) -> None:
    """The observer's columns (numpy reference of the compiled kernel): own r̂_i − δ_i and v̂_i,
    neighbours' r̂_j − r̂_i and v̂_j − v̂_i."""
    n, est = len(out), snap.estimate
    out[:, lay["estimate_error"]] = est[:, 0] - snap.measured_delta
    out[:, lay["estimate_velocity"]] = est[:, 1]
    n_slots = tables.slot_mask.shape[1]
    heard = snap.heard[:, :, 3:12].reshape(n, n_slots, 3, 3)
    rel = (heard[:, :, :2] - est[:, None, :2]) * tables.slot_mask[:, :, None, None]
    out[:, lay["neighbor_estimate"]] = rel[:, :, 0].reshape(n, -1)
    out[:, lay["neighbor_estimate_velocity"]] = rel[:, :, 1].reshape(n, -1)


def nearest_obstacle(snap: Snapshot, d_influence: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-obstacle distance (capped at d_influence [m]) and unit direction per arm."""
    n = len(snap.delta)
    dist = np.full(n, d_influence)
    direction = np.zeros((n, 3))
    prox = snap.proximity
    if len(prox):
        order = np.lexsort((prox.distance, prox.arm))
        first = order[np.r_[True, prox.arm[order][1:] != prox.arm[order][:-1]]]
        arms = prox.arm[first]
        dist[arms] = np.minimum(prox.distance[first], dist[arms])
        direction[arms] = prox.normal[first]
    return dist, direction


def bounds(layout: dict[str, slice], obs_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of an observation of ``layout``: ρ and the neighbour mask in
    [0, 1], message ages and the steps since sending ≥ 0, every other entry unbounded."""
    lo = np.full(obs_dim, -np.inf, dtype=np.float32)
    hi = np.full(obs_dim, np.inf, dtype=np.float32)
    for key in ("rho", "neighbor_mask"):
        lo[layout[key]], hi[layout[key]] = 0.0, 1.0
    for key in ("neighbor_age", "since_sent"):
        if key in layout:
            lo[layout[key]] = 0.0
    return lo, hi


def rows(template, layout, offsets, snap, tables, lower, upper, d_influence: float, talk=None) -> np.ndarray:
    """(N, obs_dim) float32: every arm's observation row (:func:`assemble`); ``talk``: a callable
    giving the send mode's columns (message ages, steps since sending, the message's drift)."""
    out = assemble(template, layout, offsets, snap, tables, lower, upper, d_influence)
    if talk is not None:
        out[:, layout["neighbor_age"].start : layout["message_drift"].stop] = talk()
    return out
