"""The safety projection of learned commands: the closest command (‖·‖₂) that satisfies the
QP's own obstacle rows (eq. 3) and merged joint box (eqs. 4–5).

    minimise ½ ‖u − u_d‖²   s.t.  B u ≤ e,  ξ⁻ ≤ u ≤ ξ⁺

B, e and ξ are the stack of the QP terms marked ``safety`` (:mod:`coop_marl.control.terms`:
the obstacle rows and the joint box, and any safety term added there), built from the same
gains as the controller's, and the solve goes through the same solver layer
(:mod:`coop_marl.control.solver`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..sim.kernels import numba
from ..specs import GainSpec
from .batch import BatchProjection, projection_unavailable
from .controller import stack
from .solver import DEFAULT_SOLVER, QPProblem, check_solver, identity, solve
from .terms import Variant, configured_terms

__all__ = ["Projection", "ProjectionResult"]

FEASIBLE_TOL = 1e-9


def feasible(u, lower, upper, G, h, tol) -> bool:
    """lower − tol ≤ u ≤ upper + tol and G u ≤ h + tol, one pass (compiled when numba is there:
    the common case of a learned command that needs no projection costs a few numpy calls else)."""
    m = u.shape[0]
    for p in range(m):
        if u[p] < lower[p] - tol or u[p] > upper[p] + tol:
            return False
    for r in range(G.shape[0]):
        acc = 0.0
        for p in range(m):
            acc += G[r, p] * u[p]
        if acc > h[r] + tol:
            return False
    return True


if numba is not None:
    feasible = numba.njit(cache=True, nogil=True)(feasible)


class ProjectionResult(NamedTuple):
    """``u`` [rad/s]; ``moved``: whether it differs from the request; ``correction`` ‖u − u_d‖.
    (A named tuple: made once per agent-step, and a frozen dataclass costs several times as much.)"""

    u: np.ndarray
    moved: bool
    correction: float
    status: str  # "unchanged", "projected" or "failed" (then u is the request clipped to the box)

    def info(self) -> dict[str, float | int]:
        """``projection_correction`` [rad/s] and ``projection_status`` as its code in :data:`PROJECTION_STATUS`."""
        return {"projection_correction": self.correction, "projection_status": PROJECTION_STATUS.index(self.status)}


#: ``info["projection_status"]`` codes: 0 unchanged, 1 projected, 2 failed.
PROJECTION_STATUS = ("unchanged", "projected", "failed")


class Projection:
    """Π(u_d) for one arm's local view, with the safety terms of the QP's gains (κ1, ε, κ2, d_s,
    d_influence for the bundled ones). :meth:`project` does every arm of a step at once, in the
    compiled pass of :mod:`coop_marl.control.batch` where it can stand for this (``batched``:
    None where it can, False never, True or an error saying why not)."""

    def __init__(self, gains: GainSpec, solver: str = DEFAULT_SOLVER, batched: bool | None = None):
        if batched not in (None, True, False):
            raise ValueError(f"batched = {batched!r}; expected True (the compiled pass), False (one arm at a time) "
                             "or None (the compiled pass where it can stand for the projection)")
        self.gains = gains
        self.solver = check_solver(solver)
        self.terms = configured_terms(gains, Variant(), safety_only=True)
        kinds = sorted({t.kind for t in self.terms} - {"inequality", "box"})
        if kinds:
            raise TypeError(f"safety terms of kind {kinds}: the projection stacks inequalities and boxes only")
        by_kind = {t.kind: t for t in self.terms}
        #: one obstacle-like and one box term (the bundled ones): called straight
        self._pair = (by_kind["inequality"], by_kind["box"]) if len(by_kind) == len(self.terms) == 2 else None
        reason = projection_unavailable(self.terms, solver)
        if batched and reason:
            raise ValueError(f"batched=True, but the compiled pass cannot stand for this projection: {reason}")
        #: the compiled pass over every arm of a step (None: one arm at a time through :meth:`__call__`)
        self.batch = BatchProjection(gains, FEASIBLE_TOL) if batched is not False and not reason else None

    def project(self, env, agents: list[str], u_desired: np.ndarray) -> list[ProjectionResult]:
        """Π of each agent's desired command (``u_desired`` (len(agents), m), in the same order)
        on ``env``'s current step: the compiled pass where it stands for the per-arm one, else
        :meth:`__call__` on each agent's local view."""
        base = env.unwrapped
        if self.batch is None:
            return [self(base.local_view(a), row) for a, row in zip(agents, u_desired)]
        index = base.agent_index
        arms = np.fromiter((index[a] for a in agents), dtype=np.int64, count=len(agents))
        u, moved, correction, status = self.batch(base.system, arms, np.ascontiguousarray(u_desired, dtype=float))
        names = PROJECTION_STATUS
        return [ProjectionResult(x, m, c, names[s]) for x, m, c, s in zip(u, moved.tolist(), correction.tolist(), status.tolist())]

    def __call__(self, view, u_desired: np.ndarray) -> ProjectionResult:
        u_d = np.asarray(u_desired, dtype=float)
        if self._pair is not None:
            rows, box = self._pair[0](view), self._pair[1](view)
        else:
            t = stack(self.terms, view)
            box, rows = t.box, t.inequality
        if feasible(u_d, box.lower, box.upper, rows.G, rows.h, FEASIBLE_TOL):
            return ProjectionResult(u_d, False, 0.0, "unchanged")
        if not len(rows):  # a box alone: the projection is the clip
            u = np.minimum(np.maximum(u_d, box.lower), box.upper)
            return ProjectionResult(u, True, float(np.linalg.norm(u - u_d)), "projected")
        sol = solve(QPProblem(identity(len(u_d)), -u_d, None, None, rows.G, rows.h, box.lower, box.upper), self.solver)
        if sol.found:
            u = np.minimum(np.maximum(sol.x, box.lower), box.upper)
            status = "projected"
        else:
            u = np.minimum(np.maximum(u_d, box.lower), box.upper)
            status = "failed"
        return ProjectionResult(u, True, float(np.linalg.norm(u - u_d)), status)
