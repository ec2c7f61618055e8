"""Every arm's QP of one step in compiled passes: the batched form of
:class:`~coop_marl.control.controller.DistributedQP` and of the safety projection
(:class:`~coop_marl.control.projection.Projection`).

The per-arm classes build a :class:`~coop_marl.views.LocalView` per arm, stack the terms'
matrices in numpy and call daqp through its Python binding: some 40 µs of Python per
agent-step around a solve of a few µs. Here one pass over the step's arrays (the
:class:`~coop_marl.views.records.Snapshot` and the neighbour tables in force) builds every live
arm's terms — the joint box (eqs. 4–5), the obstacle rows (eq. 3), the manipulability objective
(eq. 2) and eq. (1) in its patent or observer form — and solves each arm's QP with daqp's C
solver called from the compiled loop (:mod:`coop_marl.control.native`), the elastic form and the
fallback of ``docs/maths.md`` included. The arithmetic is the per-arm code's, operation for
operation, and the solver is the same function the binding calls, so the commands agree with
the reference path to round-off (1e-15 measured; tested to 1e-9 on random and bundled states,
elastic and failed cases included) and the status codes are identical.

The batched path serves the bundled terms with daqp, no warm start and no solver options;
anything else (another backend, an extra term registered in :mod:`coop_marl.control.terms`)
takes the per-arm reference path, which stays the definition (``batched=False`` on the policy
forces it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..sim.kernels import numba
from . import native
from .terms import Consensus, JointBox, Manipulability, ObserverConsensus, Obstacles

__all__ = ["BatchProjection", "BatchQP", "SafetyRows", "batch_unavailable", "projection_unavailable", "residual_commands", "safety_rows"]

_NO_BOUND = 1e30  # daqp's "no bound"
#: the terms the compiled pass implements, by kind (the bundled ones)
_BATCH_TERMS = {"objective": Manipulability, "equality": (Consensus, ObserverConsensus), "inequality": Obstacles, "box": JointBox}


def batch_unavailable(terms, solver: str, warm_start: bool | None, options: dict) -> str:
    """Why the compiled pass cannot stand for a controller of these settings ('' when it can)."""
    if native.NATIVE is None:
        return native.UNAVAILABLE
    if solver != "daqp":
        return f"solver {solver!r}: the compiled pass calls daqp"
    if warm_start or options:
        return "a warm start or solver options: the compiled pass solves cold with daqp's defaults"
    kinds = [t.kind for t in terms]
    if sorted(kinds) != sorted(_BATCH_TERMS) or any(not isinstance(t, _BATCH_TERMS[t.kind]) for t in terms):
        return f"terms {[type(t).__name__ for t in terms]}: the compiled pass implements the bundled four"
    return ""


def projection_unavailable(terms, solver: str) -> str:
    """Why the compiled pass cannot stand for a projection of these safety terms ('' when it can)."""
    if native.NATIVE is None:
        return native.UNAVAILABLE
    if solver != "daqp":
        return f"solver {solver!r}: the compiled pass calls daqp"
    if sorted(type(t).__name__ for t in terms) != ["JointBox", "Obstacles"]:
        return f"safety terms {[type(t).__name__ for t in terms]}: the compiled pass implements the joint box and the obstacle rows"
    return ""


@dataclass(slots=True, eq=False)
class SafetyRows:
    """The step's joint boxes and obstacle rows of every arm: ``box`` (N, 2, m) ξ⁻, ξ⁺;
    ``G`` (K, m), ``h`` (K,) one row per proximity pair (``keep``: the pair gives a row —
    within d_influence and moved by a joint); arm i's rows are ``order[start[i]:start[i+1]]``."""

    box: np.ndarray
    G: np.ndarray
    h: np.ndarray
    keep: np.ndarray
    start: np.ndarray
    order: np.ndarray


def _safety_kernel(q, lower, upper, vmax, kappa1, epsilon, p_arm, p_joints, p_dist, p_normal, p_point, p_vel, axes, origins,
                   kappa2, d_safe, d_influence, box, G, h, keep, start, order):
    """Fill the :class:`SafetyRows` buffers (the arithmetic of ``joint_box`` and ``obstacle_inequality``)."""
    n, m = q.shape
    for i in range(n):
        for p in range(m):
            v = vmax[p]
            box[i, 0, p] = min(max(kappa1 * (lower[p] + epsilon - q[i, p]), -v), v)
            box[i, 1, p] = min(max(kappa1 * (upper[p] - epsilon - q[i, p]), -v), v)
    count = np.zeros(n + 1, dtype=np.int64)
    jc = np.empty(3)
    for k in range(p_arm.shape[0]):
        keep[k] = False
        if p_dist[k] >= d_influence:
            continue
        i = p_arm[k]
        nonzero = False
        for p in range(m):
            g = 0.0
            if p < p_joints[k]:  # column p of the point Jacobian: a_p × (x − o_p)
                b0 = p_point[k, 0] - origins[i, p, 0]
                b1 = p_point[k, 1] - origins[i, p, 1]
                b2 = p_point[k, 2] - origins[i, p, 2]
                a0, a1, a2 = axes[i, p, 0], axes[i, p, 1], axes[i, p, 2]
                jc[0] = a1 * b2 - a2 * b1
                jc[1] = a2 * b0 - a0 * b2
                jc[2] = a0 * b1 - a1 * b0
                g = -(p_normal[k, 0] * jc[0] + p_normal[k, 1] * jc[1] + p_normal[k, 2] * jc[2])
            G[k, p] = g
            if g != 0.0:
                nonzero = True
        if not nonzero:
            continue
        keep[k] = True
        nv = p_normal[k, 0] * p_vel[k, 0] + p_normal[k, 1] * p_vel[k, 1] + p_normal[k, 2] * p_vel[k, 2]
        h[k] = kappa2 * (p_dist[k] - d_safe) - nv
        count[i + 1] += 1
    for i in range(n):
        start[i + 1] = start[i] + count[i + 1]
    fill = start[:n].copy()
    for k in range(p_arm.shape[0]):
        if keep[k]:
            i = p_arm[k]
            order[fill[i]] = k
            fill[i] += 1


def _scratch(arms, start, m, n_eq):
    """The solver buffers of a pass over ``arms``: rows for ``n_eq`` equalities and the most
    obstacle rows any of them has, bounds, sense, x, λ, daqp's problem and result structs, H, f."""
    most = 0
    for i in arms:
        most = max(most, start[i + 1] - start[i])
    width = m + n_eq + most
    return (np.empty((max(n_eq + most, 1), m)), np.empty(width), np.empty(width), np.zeros(width, dtype=np.int32), np.empty(m),
            np.empty(width), np.zeros(10, dtype=np.int64), np.zeros(8, dtype=np.int64), np.zeros((m, m)), np.empty(m))


def residual_commands(a, base, scale, vmax, out):
    """out ← base + scale · clip(a, −1, 1) ⊙ vmax, row by row (the residual map before Π);
    False, having written nothing past that row, when an action is NaN or infinite."""
    n, m = a.shape
    for r in range(n):
        for k in range(m):
            x = a[r, k]
            if not np.isfinite(x):
                return False
            out[r, k] = base[r, k] + scale * min(max(x, -1.0), 1.0) * vmax[k]
    return True


def _qp_kernel(arms, address, settings, flags, gains, J, grad, mu, delta, est, rows, index, mask, ages, informed, ref, ref_vel,
               box, G, h, start, order, u, status, slack):
    """Every arm of ``arms``: eq. (1)'s right side, the objective, the strict solve, the elastic
    one if the strict has no solution, the fallback if neither has; ``u``, ``status`` (0 optimal,
    1 elastic, 2 failed) and ``slack`` ‖J u − d‖ written at the arm's row. ``flags``: observer,
    feed-forward, predict, log-manipulability; ``gains``: c0, c1, λ, dt."""
    observer, feedforward, predict, log_mu = flags[0], flags[1], flags[2], flags[3]
    c0, c1, lam, dt = gains[0], gains[1], gains[2], gains[3]
    m = J.shape[2]
    A, upper, lower, sense, x, lam_out, problem, result, H, f = scratch(arms, start, m, 3)
    d = np.empty(3)
    dj = np.empty(3)
    per_arm = ref.shape[0] > 1  # one reference (1, 3), or each arm's (N, 3): the copies of a vector engine
    for i in arms:
        ri = i if per_arm else 0
        # --- eq. (2): q = −c1 ∂μ/∂θ (or the log form) ---
        for p in range(m):
            g = grad[i, p]
            if log_mu:
                g = 2.0 * g / max(mu[i], 1e-12)
            f[p] = -c1 * g
        # --- eq. (1): d = c0 · consensus target (+ feed-forward) ---
        has_ref = observer or informed[i]
        deg = 0
        for k in range(mask.shape[1]):
            if mask[i, k]:
                deg += 1
        weight = 1.0 + deg + (1.0 if has_ref else 0.0)
        for a in range(3):
            d[a] = delta[i, a] * (1.0 - weight)
        for k in range(mask.shape[1]):
            if not mask[i, k]:
                continue
            r = index[i, k]
            for a in range(3):
                dj[a] = rows[r, a]
            if predict and ages[i, k]:
                tau = ages[i, k] * dt
                curve = 0.5 * tau * tau
                for a in range(3):
                    dj[a] = dj[a] + tau * rows[r, 6 + a] + curve * rows[r, 9 + a]
            for a in range(3):
                d[a] += dj[a]
        if observer:
            for a in range(3):
                d[a] += est[i, 0, a]
        elif has_ref:
            for a in range(3):
                d[a] += ref[ri, a]
        scale = c0 / weight
        for a in range(3):
            d[a] *= scale
        if observer:
            half = 0.5 * dt
            for a in range(3):
                d[a] += est[i, 1, a]
            for a in range(3):
                d[a] += half * est[i, 2, a]
        elif feedforward and has_ref:
            for a in range(3):
                d[a] += ref_vel[ri, a]
        # --- the strict QP: bounds, the 3 equality rows, the obstacle rows ---
        n_in = start[i + 1] - start[i]
        for p in range(m):
            for c in range(m):
                H[p, c] = 0.0
            H[p, p] = 1.0
            upper[p] = box[i, 1, p]
            lower[p] = box[i, 0, p]
            sense[p] = 0
        for a in range(3):
            for p in range(m):
                A[a, p] = J[i, a, p]
            upper[m + a] = d[a]
            lower[m + a] = d[a]
            sense[m + a] = 5
        for r in range(n_in):
            k = order[start[i] + r]
            for p in range(m):
                A[3 + r, p] = G[k, p]
            upper[m + 3 + r] = h[k]
            lower[m + 3 + r] = -_NO_BOUND
            sense[m + 3 + r] = 0
        flag = native.quadprog(address, settings, H, f, A, 3 + n_in, upper, lower, sense, x, lam_out, problem, result)
        code = 0
        if not _found(flag, x):
            # --- the elastic form: ½ xᵀ(I + λ JᵀJ)x + (q − λ Jᵀd)ᵀx over the box and obstacle rows ---
            code = 1
            for p in range(m):
                for c in range(m):
                    acc = 0.0
                    for a in range(3):
                        acc += (lam * J[i, a, p]) * J[i, a, c]
                    H[p, c] += acc
                acc = 0.0
                for a in range(3):
                    acc += (lam * J[i, a, p]) * d[a]
                f[p] = f[p] - acc
            for r in range(n_in):
                k = order[start[i] + r]
                for p in range(m):
                    A[r, p] = G[k, p]
                upper[m + r] = h[k]
                lower[m + r] = -_NO_BOUND
                sense[m + r] = 0
            flag = native.quadprog(address, settings, H, f, A, n_in, upper, lower, sense, x, lam_out, problem, result)
            if not _found(flag, x):
                code = 2
        for p in range(m):
            lo, hi = box[i, 0, p], box[i, 1, p]
            v = x[p] if code < 2 else 0.0  # the fallback: the command nearest to zero inside the box
            u[i, p] = min(max(v, lo), hi)
        status[i] = code
        s = 0.0
        if code:
            for a in range(3):
                acc = 0.0
                for p in range(m):
                    acc += J[i, a, p] * u[i, p]
                acc -= d[a]
                s += acc * acc
            s = np.sqrt(s)
        slack[i] = s


def _found_py(flag, x):
    if flag != 1:
        return False
    s = 0.0
    for p in range(x.shape[0]):
        s += x[p] * x[p]
    return np.isfinite(s)


def _project_kernel(arms, address, settings, u_d, box, G, h, start, order, tol, u, moved, correction, status):
    """Π(u_d[r]) for arm ``arms[r]`` of every row r (:class:`~coop_marl.control.projection.Projection`):
    unchanged when feasible to ``tol``, the clip when only the box binds, else daqp's
    min ½‖u − u_d‖² over the box and the obstacle rows (the clip of u_d if that fails). Outputs
    by row; ``status`` 0 unchanged, 1 projected, 2 failed."""
    m = u_d.shape[1]
    A, upper, lower, sense, x, lam_out, problem, result, H, f = scratch(arms, start, m, 0)
    for p in range(m):
        H[p, p] = 1.0
    for row in range(arms.shape[0]):
        i = arms[row]
        n_in = start[i + 1] - start[i]
        ok = True
        for p in range(m):
            if u_d[row, p] < box[i, 0, p] - tol or u_d[row, p] > box[i, 1, p] + tol:
                ok = False
                break
        if ok:
            for r in range(n_in):
                k = order[start[i] + r]
                acc = 0.0
                for p in range(m):
                    acc += G[k, p] * u_d[row, p]
                if acc > h[k] + tol:
                    ok = False
                    break
        if ok:
            for p in range(m):
                u[row, p] = u_d[row, p]
            moved[row] = False
            correction[row] = 0.0
            status[row] = 0
            continue
        code = 1
        solved = False
        if n_in:
            for p in range(m):
                f[p] = -u_d[row, p]
                upper[p] = box[i, 1, p]
                lower[p] = box[i, 0, p]
                sense[p] = 0
            for r in range(n_in):
                k = order[start[i] + r]
                for p in range(m):
                    A[r, p] = G[k, p]
                upper[m + r] = h[k]
                lower[m + r] = -_NO_BOUND
                sense[m + r] = 0
            flag = native.quadprog(address, settings, H, f, A, n_in, upper, lower, sense, x, lam_out, problem, result)
            solved = _found(flag, x)
            if not solved:
                code = 2
        s = 0.0
        for p in range(m):
            v = x[p] if solved else u_d[row, p]
            w = min(max(v, box[i, 0, p]), box[i, 1, p])
            u[row, p] = w
            s += (w - u_d[row, p]) * (w - u_d[row, p])
        moved[row] = True
        correction[row] = np.sqrt(s)
        status[row] = code


def _residual_project_kernel(arms, address, settings, a, base, scale, vmax, box, G, h, start, order, tol, u_d, u, moved,
                            correction, status):
    """The residual map u_d = base + α · clip(a, −1, 1) ⊙ θ̇max row by row, then
    :func:`_project_kernel`; False (nothing projected) when an action is NaN or infinite."""
    if not residual_commands(a, base, scale, vmax, u_d):
        return False
    project_kernel(arms, address, settings, u_d, box, G, h, start, order, tol, u, moved, correction, status)
    return True


def _qp_step_kernel(arms, address, settings, flags, gains, safety, lower, upper, vmax, q, J, grad, mu, delta, est, axes, origins,
                    p_arm, p_joints, p_dist, p_normal, p_point, p_vel, rows, index, mask, ages, informed, ref, ref_vel,
                    box, G, h, keep, start, order, u, status, slack):
    """The step's safety rows (``safety``: κ1, ε, κ2, d_s, d_influence) and then every arm's QP:
    :func:`_safety_kernel` and :func:`_qp_kernel` in one call (one dispatch per step)."""
    safety_kernel(q, lower, upper, vmax, safety[0], safety[1], p_arm, p_joints, p_dist, p_normal, p_point, p_vel, axes, origins,
                  safety[2], safety[3], safety[4], box, G, h, keep, start, order)
    qp_kernel(arms, address, settings, flags, gains, J, grad, mu, delta, est, rows, index, mask, ages, informed, ref, ref_vel,
              box, G, h, start, order, u, status, slack)


if numba is not None:
    _found = numba.njit(cache=True, nogil=True)(_found_py)
    scratch = numba.njit(cache=True, nogil=True)(_scratch)
    residual_commands = numba.njit(cache=True, nogil=True)(residual_commands)
    safety_kernel = numba.njit(cache=True, nogil=True)(_safety_kernel)
    qp_kernel = numba.njit(cache=True, nogil=True)(_qp_kernel)
    qp_step_kernel = numba.njit(cache=True, nogil=True)(_qp_step_kernel)
    project_kernel = numba.njit(cache=True, nogil=True)(_project_kernel)
    residual_project_kernel = numba.njit(cache=True, nogil=True)(_residual_project_kernel)
else:  # pragma: no cover - the batched path needs numba (batch_unavailable says so)
    _found, scratch = _found_py, _scratch
    safety_kernel = qp_kernel = qp_step_kernel = project_kernel = residual_project_kernel = None


class _Buffers:
    """Arrays a pass writes every step, kept between steps (the obstacle rows grow as needed).
    What a step's :class:`SafetyRows` hands out are views of them, valid for that step."""

    def __init__(self):
        self.shape = None
        self._rows: SafetyRows | None = None  # the last views handed out

    def rows_for(self, n: int, m: int, k: int) -> SafetyRows:
        if self.shape is None or self.shape[:2] != (n, m) or self.shape[2] < k:
            cap = max(k, 8 if self.shape is None else 2 * self.shape[2])
            self.shape = (n, m, cap)
            self.box, self.G, self.h = np.empty((n, 2, m)), np.empty((cap, m)), np.empty(cap)
            self.keep, self.start, self.order = np.zeros(cap, dtype=np.bool_), np.zeros(n + 1, dtype=np.int64), np.empty(cap, dtype=np.int64)
            self._rows = None
        self.start[0] = 0
        if self._rows is None or len(self._rows.h) != k:  # the same buffers and row count: the same views
            self._rows = SafetyRows(self.box, self.G[:k], self.h[:k], self.keep[:k], self.start, self.order[:k])
        return self._rows


def _gains_key(g) -> tuple:
    return ("safety", float(g.kappa1), float(g.epsilon), float(g.kappa2), float(g.d_safe),
            np.inf if g.d_influence is None else float(g.d_influence))


def _proximity_arrays(prox) -> tuple:
    return (np.asarray(prox.arm, dtype=np.int64), np.asarray(prox.joints, dtype=np.int64), prox.distance, prox.normal, prox.point,
            prox.other_velocity)


def safety_rows(system, gains, buffers: _Buffers | None = None, key: tuple | None = None) -> SafetyRows:
    """The step's :class:`SafetyRows` for the safety gains of ``gains`` (κ1, ε, κ2, d_s,
    d_influence), built once per step and shared (the QP's pass and the projection's read the
    same). ``key``: ``_gains_key(gains)``, when the caller keeps it."""
    key = key or _gains_key(gains)
    memo = system.step_memo()
    found = memo.get(key)
    if found is not None:
        return found
    meas, prox = system.snapshot.measured, system.snapshot.proximity
    n, m = meas.q.shape
    out = (buffers or _Buffers()).rows_for(n, m, len(prox))
    safety_kernel(meas.q, system.lower, system.upper, system.vmax, key[1], key[2], *_proximity_arrays(prox), meas.axes, meas.origins,
                  key[3], key[4], key[5], out.box, out.G, out.h, out.keep, out.start, out.order)
    memo[key] = out
    return out


class BatchQP:
    """Every live arm's command of one step (the controller of ``gains`` in the given form),
    from the env's :class:`~coop_marl.system.ArmSystem`.

    Calling it returns ``(u, status, slack, seconds)``: (N, m) commands [rad/s] at the arms'
    rows, the status codes of :data:`~coop_marl.control.controller.QP_STATUS`, the slack
    ‖J u − d‖ [m/s] (0 when optimal) and the wall time of the compiled pass [s]."""

    def __init__(self, gains, observer: bool, feedforward: bool, predict: bool):
        if gains.manipulability not in ("yoshikawa", "log"):
            raise ValueError(f"manipulability variant {gains.manipulability!r}; expected 'yoshikawa' or 'log'")
        self.gains = gains
        self.flags = np.array([observer, feedforward, predict, gains.manipulability == "log"], dtype=np.bool_)
        self.numbers = np.array([gains.c0, gains.c1, gains.slack_weight, 0.0])
        self._key = _gains_key(gains)
        self.safety = np.array(self._key[1:])
        self._buffers = _Buffers()
        self._status, self._slack = np.zeros(0, dtype=np.int64), np.zeros(0)

    def __call__(self, system, arms: np.ndarray, centralised: bool = False):
        t0 = time.perf_counter()
        snap = system.snapshot
        heard, index, mask, ages, informed = system.heard_tables(centralised)
        meas = snap.measured
        n, m = meas.q.shape
        u = np.zeros((n, m))  # arms outside ``arms`` hold zeros
        if len(self._status) != n:
            self._status, self._slack = np.zeros(n, dtype=np.int64), np.zeros(n)
        status, slack = self._status, self._slack
        self.numbers[3] = system.scenario.dt
        lib = native.NATIVE
        memo = system.step_memo()
        rows = memo.get(self._key)
        ref, ref_vel = snap.reference.reshape(-1, 3), snap.reference_velocity.reshape(-1, 3)  # one, or each arm's
        if rows is None:  # this step's safety rows too, in the same call
            prox = snap.proximity
            rows = memo[self._key] = self._buffers.rows_for(n, m, len(prox))
            qp_step_kernel(arms, lib.address, lib.settings, self.flags, self.numbers, self.safety, system.lower, system.upper, system.vmax,
                           meas.q, meas.jacobian, meas.manipulability_gradient, meas.manipulability, snap.measured_delta, snap.estimate,
                           meas.axes, meas.origins, *_proximity_arrays(prox), heard, index, mask, ages, informed, ref,
                           ref_vel, rows.box, rows.G, rows.h, rows.keep, rows.start, rows.order, u, status, slack)
        else:
            qp_kernel(arms, lib.address, lib.settings, self.flags, self.numbers, meas.jacobian, meas.manipulability_gradient,
                      meas.manipulability, snap.measured_delta, snap.estimate, heard, index, mask, ages, informed, ref,
                      ref_vel, rows.box, rows.G, rows.h, rows.start, rows.order, u, status, slack)
        return u, status, slack, time.perf_counter() - t0


class BatchProjection:
    """Π of every given arm's desired command in one compiled pass (the safety terms of ``gains``)."""

    def __init__(self, gains, tol: float):
        self.gains, self.tol = gains, tol
        self._buffers = _Buffers()
        self._key = _gains_key(gains)

    def __call__(self, system, arms: np.ndarray, u_desired: np.ndarray):
        """(u, moved, correction, status), row r for arm ``arms[r]`` and its ``u_desired[r]``."""
        rows = safety_rows(system, self.gains, self._buffers, self._key)
        k, m = u_desired.shape
        u, moved, corr, status = np.empty((k, m)), np.empty(k, dtype=np.bool_), np.empty(k), np.empty(k, dtype=np.int64)
        lib = native.NATIVE
        project_kernel(arms, lib.address, lib.settings, u_desired, rows.box, rows.G, rows.h, rows.start, rows.order, self.tol,
                       u, moved, corr, status)
        return u, moved, corr, status

    def residual(self, system, arms: np.ndarray, actions: np.ndarray, base: np.ndarray, scale: float, vmax: np.ndarray):
        """Π(base + α · clip(a, −1, 1) ⊙ θ̇max) by row, in one call (the residual policies' map):
        ``(u, moved, correction, status)``, or None when an action is NaN or infinite."""
        rows = safety_rows(system, self.gains, self._buffers, self._key)
        k, m = actions.shape
        u_d, u = np.empty((k, m)), np.empty((k, m))
        moved, corr, status = np.empty(k, dtype=np.bool_), np.empty(k), np.empty(k, dtype=np.int64)
        lib = native.NATIVE
        if not residual_project_kernel(arms, lib.address, lib.settings, actions, base, scale, vmax, rows.box, rows.G, rows.h, rows.start,
                                       rows.order, self.tol, u_d, u, moved, corr, status):
            return None
        return u, moved, corr, status
