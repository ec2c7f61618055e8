"""Compiled (numba) form of :func:`coop_marl.sim.kinematics.compute_state`.

The numpy implementation in :mod:`coop_marl.sim.kinematics` is the reference and is what the
finite-difference tests read; this kernel computes the same quantities in one pass per arm,
without numpy's per-call overhead, which dominates for a few 7-joint arms. Tests check that
both agree to 1e-12. Set ``COOP_MARL_NO_NUMBA=1`` to use numpy only.
"""

from __future__ import annotations

import os

import numpy as np

try:
    if os.environ.get("COOP_MARL_NO_NUMBA"):
        raise ImportError("disabled by COOP_MARL_NO_NUMBA")
    import numba
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None

AVAILABLE = numba is not None


def _state_kernel(offsets, local_axes, tool, bases, q, origins, axes, ee, jac, mu, grad):
    n_arms, m = q.shape
    T = np.empty((4, 4))
    L = np.empty((4, 4))
    R = np.empty((4, 4))
    M = np.empty((3, 3))
    Minv = np.empty((3, 3))
    P = np.empty((m, 3))
    V = np.empty((m, 3))
    W = np.empty((m, 3))
    for n in range(n_arms):
        for a in range(4):
            for b in range(4):
                T[a, b] = bases[n, a, b]
        for k in range(m):
            c = np.cos(q[n, k])
            s = np.sin(q[n, k])
            x, y, z = local_axes[k, 0], local_axes[k, 1], local_axes[k, 2]
            C = 1.0 - c
            # R = rotation about the local axis (Rodrigues), homogeneous
            R[0, 0] = c + x * x * C
            R[0, 1] = x * y * C - z * s
            R[0, 2] = x * z * C + y * s
            R[1, 0] = y * x * C + z * s
            R[1, 1] = c + y * y * C
            R[1, 2] = y * z * C - x * s
            R[2, 0] = z * x * C - y * s
            R[2, 1] = z * y * C + x * s
            R[2, 2] = c + z * z * C
            R[0, 3] = R[1, 3] = R[2, 3] = 0.0
            R[3, 0] = R[3, 1] = R[3, 2] = 0.0
            R[3, 3] = 1.0
            # L = T @ offsets[k] ; T = L @ R
            for a in range(4):
                for b in range(4):
                    acc = 0.0
                    for e in range(4):
                        acc += T[a, e] * offsets[k, e, b]
                    L[a, b] = acc
            for a in range(4):
                for b in range(4):
                    acc = 0.0
                    for e in range(4):
                        acc += L[a, e] * R[e, b]
                    T[a, b] = acc
            for a in range(3):
                origins[n, k, a] = T[a, 3]
                axes[n, k, a] = T[a, 0] * x + T[a, 1] * y + T[a, 2] * z
        for a in range(3):
            acc = T[a, 3]
            for e in range(3):
                acc += T[a, e] * tool[e, 3]
            ee[n, a] = acc
        # Jacobian columns a_k × (r − o_k)
        for k in range(m):
            dx = ee[n, 0] - origins[n, k, 0]
            dy = ee[n, 1] - origins[n, k, 1]
            dz = ee[n, 2] - origins[n, k, 2]
            ax, ay, az = axes[n, k, 0], axes[n, k, 1], axes[n, k, 2]
            jac[n, 0, k] = ay * dz - az * dy
            jac[n, 1, k] = az * dx - ax * dz
            jac[n, 2, k] = ax * dy - ay * dx
        # M = J Jᵀ, its determinant and inverse (adjugate)
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for k in range(m):
                    acc += jac[n, a, k] * jac[n, b, k]
                M[a, b] = acc
        c00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
        c01 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
        c02 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
        det = M[0, 0] * c00 + M[0, 1] * c01 + M[0, 2] * c02
        if det > 0.0:
            inv = 1.0 / det
            Minv[0, 0] = c00 * inv
            Minv[1, 0] = c01 * inv
            Minv[2, 0] = c02 * inv
            Minv[0, 1] = (M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]) * inv
            Minv[1, 1] = (M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]) * inv
            Minv[2, 1] = (M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]) * inv
            Minv[0, 2] = (M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]) * inv
            Minv[1, 2] = (M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]) * inv
            Minv[2, 2] = (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]) * inv
            mu[n] = np.sqrt(det)
        else:
            for a in range(3):
                for b in range(3):
                    Minv[a, b] = 0.0
            mu[n] = 0.0
        # ∂μ/∂θ_j = μ [a_j · Σ_{k≥j} J_k × P_k + J_j · Σ_{k<j} P_k × a_k], P_k = (J Jᵀ)⁻¹ J_k
        for k in range(m):
            for a in range(3):
                P[k, a] = Minv[a, 0] * jac[n, 0, k] + Minv[a, 1] * jac[n, 1, k] + Minv[a, 2] * jac[n, 2, k]
            j0, j1, j2 = jac[n, 0, k], jac[n, 1, k], jac[n, 2, k]
            V[k, 0] = j1 * P[k, 2] - j2 * P[k, 1]
            V[k, 1] = j2 * P[k, 0] - j0 * P[k, 2]
            V[k, 2] = j0 * P[k, 1] - j1 * P[k, 0]
            ax, ay, az = axes[n, k, 0], axes[n, k, 1], axes[n, k, 2]
            W[k, 0] = P[k, 1] * az - P[k, 2] * ay
            W[k, 1] = P[k, 2] * ax - P[k, 0] * az
            W[k, 2] = P[k, 0] * ay - P[k, 1] * ax
        s0 = s1 = s2 = 0.0
        for j in range(m - 1, -1, -1):
            s0 += V[j, 0]
            s1 += V[j, 1]
            s2 += V[j, 2]
            grad[n, j] = axes[n, j, 0] * s0 + axes[n, j, 1] * s1 + axes[n, j, 2] * s2
        t0 = t1 = t2 = 0.0
        for j in range(m):
            grad[n, j] += jac[n, 0, j] * t0 + jac[n, 1, j] * t1 + jac[n, 2, j] * t2
            grad[n, j] *= mu[n]
            t0 += W[j, 0]
            t1 += W[j, 1]
            t2 += W[j, 2]


if AVAILABLE:
    state_kernel = numba.njit(cache=True, fastmath=False, nogil=True)(_state_kernel)
else:  # pragma: no cover
    state_kernel = None


def _box_gap2(lo_a, hi_a, lo_b, hi_b):
    """Squared distance [m²] between two axis-aligned boxes (0 when they overlap)."""
    d2 = 0.0
    for a in range(3):
        g = max(lo_b[a] - hi_a[a], lo_a[a] - hi_b[a], 0.0)
        d2 += g * g
    return d2


if AVAILABLE:  # compiled before the kernel that calls it
    _box_gap2 = numba.njit(cache=True, nogil=True, inline="always")(_box_gap2)


def _clamp01(x):
    return min(max(x, 0.0), 1.0)


def _segment_gap2(p1, q1, p2, q2):
    """Squared distance [m²] between the segments p1–q1 and p2–q2 (3-vectors): the closest
    points' parameters s, t in [0, 1] (Ericson, *Real-Time Collision Detection*, 5.1.9)."""
    d1x, d1y, d1z = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d2x, d2y, d2z = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    tiny = 1e-18
    if a <= tiny and e <= tiny:
        s = t = 0.0
    elif a <= tiny:
        s, t = 0.0, _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= tiny:
            s, t = _clamp01(-c / a), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 0.0 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = _clamp01(-c / a), 0.0
            elif t > 1.0:
                s, t = _clamp01((b - c) / a), 1.0
    gx = rx + d1x * s - d2x * t
    gy = ry + d1y * s - d2y * t
    gz = rz + d1z * s - d2z * t
    return gx * gx + gy * gy + gz * gz


def _polyline_point(base, origins, tool, k):
    """Point k of an arm's polyline: its base, its joint origins, its tool point."""
    if k == 0:
        return base
    if k <= origins.shape[0]:
        return origins[k - 1]
    return tool


def _polyline_gap2(base_i, origins_i, tool_i, base_j, origins_j, tool_j, stop2):
    """Squared distance [m²] between two arms' polylines (base → joint origins → tool), or a
    value below ``stop2`` as soon as one pair of segments is closer than √stop2."""
    points = origins_i.shape[0] + 2
    best = np.inf
    for a in range(points - 1):
        p1 = _polyline_point(base_i, origins_i, tool_i, a)
        q1 = _polyline_point(base_i, origins_i, tool_i, a + 1)
        for b in range(points - 1):
            g = _segment_gap2(p1, q1, _polyline_point(base_j, origins_j, tool_j, b),
                              _polyline_point(base_j, origins_j, tool_j, b + 1))
            if g < best:
                best = g
                if best < stop2:
                    return best
    return best


if AVAILABLE:  # compiled before the kernel that calls them
    _clamp01 = numba.njit(cache=True, nogil=True, inline="always")(_clamp01)
    _segment_gap2 = numba.njit(cache=True, nogil=True)(_segment_gap2)
    _polyline_point = numba.njit(cache=True, nogil=True)(_polyline_point)
    _polyline_gap2 = numba.njit(cache=True, nogil=True)(_polyline_gap2)


def _padded_boxes(base_pos, origins, tools, pad):
    """Each arm's box around its base, joint origins and tool, padded by ``pad``: (N, 3) lows and highs."""
    n, m, _ = origins.shape
    lo = np.empty((n, 3))
    hi = np.empty((n, 3))
    for i in range(n):
        for a in range(3):
            l = min(base_pos[i, a], tools[i, a])
            h = max(base_pos[i, a], tools[i, a])
            for k in range(m):
                v = origins[i, k, a]
                l = min(l, v)
                h = max(h, v)
            lo[i, a] = l - pad
            hi[i, a] = h + pad
    return lo, hi


def _obstacle_pairs(lo, hi, obs_lo, obs_hi, m2, obs_pairs):
    """Write the (arm, obstacle) pairs whose boxes are within √m2 into ``obs_pairs``; their count."""
    no = 0
    for i in range(lo.shape[0]):
        for k in range(obs_lo.shape[0]):
            if _box_gap2(lo[i], hi[i], obs_lo[k], obs_hi[k]) < m2:
                obs_pairs[no, 0] = i
                obs_pairs[no, 1] = k
                no += 1
    return no


if AVAILABLE:
    _padded_boxes = numba.njit(cache=True, nogil=True)(_padded_boxes)
    _obstacle_pairs = numba.njit(cache=True, nogil=True)(_obstacle_pairs)


def _prune_kernel(base_pos, origins, tools, pad, obs_pos, obs_extent, margin, arm_pairs, obs_pairs):
    """Boxes around every arm (base, joint origins, tool; padded) against each other and the
    obstacles' boxes (centre ± half extent); writes the pairs closer than ``margin`` and returns
    their counts. Two arms whose boxes are that close are kept only if their polylines are also
    within ``margin + 2 pad`` (+1 nm for rounding): each arm's geometry lies within ``pad`` of its
    polyline (the robot's ``link_radius``), so no point of two arms farther apart than that can be
    within ``margin``."""
    n, m, _ = origins.shape
    obs_lo = obs_pos - obs_extent
    obs_hi = obs_pos + obs_extent
    lo, hi = _padded_boxes(base_pos, origins, tools, pad)
    m2 = margin * margin
    reach = margin + 2.0 * pad + 1e-9
    reach2 = reach * reach
    na = 0
    for i in range(n):
        for j in range(i + 1, n):
            if (_box_gap2(lo[i], hi[i], lo[j], hi[j]) < m2
                    and _polyline_gap2(base_pos[i], origins[i], tools[i], base_pos[j], origins[j], tools[j], reach2) < reach2):
                arm_pairs[na, 0] = i
                arm_pairs[na, 1] = j
                na += 1
    return na, _obstacle_pairs(lo, hi, obs_lo, obs_hi, m2, obs_pairs)


if AVAILABLE:
    prune_kernel = numba.njit(cache=True, nogil=True)(_prune_kernel)
else:  # pragma: no cover
    prune_kernel = None


def _sweep_kernel(base_pos, origins, tools, pad, obs_pos, obs_extent, margin, arm_pairs, obs_pairs):
    """:func:`_prune_kernel`'s pairs without its all-pairs loop, for many arms: sweep and prune
    along x (the boxes sorted by their lower x; a box meets only those that start within
    ``margin`` of its upper x), O(N log N + pairs). Writes at most ``len(arm_pairs)`` arm pairs
    (i < j, in the order found) and returns how many there are (more than were written: grow the
    buffer and call again) and the obstacle pairs' count."""
    n, m, _ = origins.shape
    obs_lo = obs_pos - obs_extent
    obs_hi = obs_pos + obs_extent
    lo, hi = _padded_boxes(base_pos, origins, tools, pad)
    m2 = margin * margin
    reach = margin + 2.0 * pad + 1e-9
    reach2 = reach * reach
    order = np.argsort(lo[:, 0])
    cap = arm_pairs.shape[0]
    na = 0
    for x in range(n):
        i = order[x]
        for y in range(x + 1, n):
            j = order[y]
            if lo[j, 0] - hi[i, 0] >= margin:  # this box and every later one start too far along x
                break
            if (_box_gap2(lo[i], hi[i], lo[j], hi[j]) < m2
                    and _polyline_gap2(base_pos[i], origins[i], tools[i], base_pos[j], origins[j], tools[j], reach2) < reach2):
                if na < cap:
                    arm_pairs[na, 0] = min(i, j)
                    arm_pairs[na, 1] = max(i, j)
                na += 1
    return na, _obstacle_pairs(lo, hi, obs_lo, obs_hi, m2, obs_pairs)


if AVAILABLE:
    sweep_kernel = numba.njit(cache=True, nogil=True)(_sweep_kernel)
else:  # pragma: no cover
    sweep_kernel = None


def _prune_blocks_kernel(arm_start, obs_start, base_pos, origins, tools, pad, obs_pos, obs_extent, margin, arm_pairs, arm_room,
                         obs_pairs, obs_room, counts):
    """:func:`_prune_kernel` of every block c of arms ``arm_start[c]:arm_start[c + 1]`` against
    its own obstacles ``obs_start[c]:obs_start[c + 1]`` (the copies of a vector engine: a block never
    meets another), in one call: block c's pairs (in its own indices) go to
    ``arm_pairs[arm_room[c]:]`` and ``obs_pairs[obs_room[c]:]``, their counts to ``counts[c]``."""
    for c in range(arm_start.shape[0] - 1):
        a0, a1, o0, o1 = arm_start[c], arm_start[c + 1], obs_start[c], obs_start[c + 1]
        na, no = prune_kernel(base_pos[a0:a1], origins[a0:a1], tools[a0:a1], pad, obs_pos[o0:o1], obs_extent[o0:o1], margin,
                              arm_pairs[arm_room[c]:arm_room[c + 1]], obs_pairs[obs_room[c]:obs_room[c + 1]])
        counts[c, 0] = na
        counts[c, 1] = no


if AVAILABLE:
    prune_blocks_kernel = numba.njit(cache=True, nogil=True)(_prune_blocks_kernel)
else:  # pragma: no cover
    prune_blocks_kernel = None


# --- the env step's per-arm numbers --------------------------------------------------------------
# One implementation each: compiled when numba is there, else the same loops interpreted. A few
# 7-joint arms make every numpy call cost more than its arithmetic; these replace a dozen calls.
def compiled(fn):
    """``fn`` compiled by numba when it is installed, else ``fn`` itself."""
    return numba.njit(cache=True, nogil=True)(fn) if AVAILABLE else fn


@compiled
def clip_commands(stacked, rows, vmax, tol, u, over):
    """u[rows[r]] ← stacked[r] clipped to ±vmax; over[rows[r]] ← some |stacked[r, k]| > vmax[k] + tol.

    Returns False, having written nothing past that row, when a value is NaN or infinite."""
    m = vmax.shape[0]
    for r in range(stacked.shape[0]):
        i = rows[r]
        flag = False
        for k in range(m):
            x = stacked[r, k]
            if not np.isfinite(x):
                return False
            v = vmax[k]
            if abs(x) > v + tol:
                flag = True
            u[i, k] = min(max(x, -v), v)
        over[i] = flag
    return True


@compiled
def integrate(q, u, dt, lower, upper, q_out, dq_out, stopped):
    """θ ← θ + u·dt, a joint past its limit stopped there (its velocity then what it moved over
    dt); ``stopped[i]``: some joint of arm i hit an end stop."""
    n, m = q.shape
    for i in range(n):
        hit = False
        for k in range(m):
            x = q[i, k] + u[i, k] * dt
            if x < lower[k] or x > upper[k]:
                x = min(max(x, lower[k]), upper[k])
                dq_out[i, k] = (x - q[i, k]) / dt
                hit = True
            else:
                dq_out[i, k] = u[i, k]
            q_out[i, k] = x
        stopped[i] = hit


@compiled
def outside_limits(q, lower, upper, tol, out):
    """``out[i]``: some joint angle of arm i is below lower − tol or above upper + tol."""
    n, m = q.shape
    for i in range(n):
        hit = False
        for k in range(m):
            if q[i, k] < lower[k] - tol or q[i, k] > upper[k] + tol:
                hit = True
        out[i] = hit


@compiled
def min_at(out, index, values):
    """out[index[k]] ← min(out[index[k]], values[k]) for every k (numpy's ``minimum.at``, which is slow)."""
    for k in range(index.shape[0]):
        i = index[k]
        if values[k] < out[i]:
            out[i] = values[k]
