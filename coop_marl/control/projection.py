"""The safety projection of learned commands: the closest command (‖·‖₂) that satisfies the
QP's own obstacle rows (eq. 3) and merged joint box (eqs. 4–5).

    minimise ½ ‖u − u_d‖²   s.t.  B u ≤ e,  ξ⁻ ≤ u ≤ ξ⁺

The rows come from the same term modules as the controller's (:mod:`coop_marl.terms`) and the
solve from the same solver layer (:mod:`coop_marl.solver`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..sim.kernels import numba
from ..specs import GainSpec
from .solver import DEFAULT_SOLVER, QPProblem, identity, solve
from .terms import joint_box, obstacle_inequality

__all__ = ["Projection", "ProjectionResult"]

_FEASIBLE_TOL = 1e-9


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
    """Π(u_d) for one arm's local view, with the gains of the QP (κ1, ε, κ2, d_s, d_influence)."""

    def __init__(self, gains: GainSpec, solver: str = DEFAULT_SOLVER):
        self.gains = gains
        self.solver = solver

    def __call__(self, view, u_desired: np.ndarray) -> ProjectionResult:
        g = self.gains
        u_d = np.asarray(u_desired, dtype=float)
        box = joint_box(view, g.kappa1, g.epsilon)
        rows = obstacle_inequality(view, g.kappa2, g.d_safe, g.d_influence)
        if feasible(u_d, box.lower, box.upper, rows.G, rows.h, _FEASIBLE_TOL):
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
