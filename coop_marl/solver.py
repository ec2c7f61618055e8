"""One call to solve a small dense QP with any backend: ``solve(problem, solver=...)``.

    minimise ½ xᵀ P x + qᵀ x   s.t.  A x = b,  G x ≤ h,  lb ≤ x ≤ ub

``daqp`` goes through its native API (bounds passed as simple bounds, warm start from the
previous primal solution); every other backend goes through :func:`qpsolvers.solve_problem`.
Options are passed through to the backend.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import qpsolvers

from .errors import CoopMarlError

__all__ = ["DEFAULT_SOLVER", "NoSolutionFound", "QPProblem", "QPSolution", "available_solvers", "solve"]

#: The fastest backend that passes the tests, measured by ``scripts/bench_qp.py``.
DEFAULT_SOLVER = "daqp"

#: Options applied unless the caller overrides them: first-order backends are asked for the
#: accuracy of the active-set ones, so that every backend returns the same command.
DEFAULT_OPTIONS: dict[str, dict] = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 100000},
    "proxqp": {"eps_abs": 1e-9},
    "piqp": {"eps_abs": 1e-9, "eps_rel": 1e-9},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
}

#: Backends whose warm start is trusted here (proxsuite 0.8's was seen to return wrong answers).
WARM_START_SOLVERS = frozenset({"daqp", "osqp"})


class NoSolutionFound(CoopMarlError):
    """The backend reported no solution (infeasible, or it gave up)."""


@dataclass(frozen=True, eq=False)
class QPProblem:
    """A dense QP; optional parts are None."""

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class QPSolution:
    """``x`` (None when not found), ``found``, wall time of the solve [s], backend name."""

    x: np.ndarray | None
    found: bool
    solve_time: float
    solver: str
    detail: str = ""


def available_solvers() -> list[str]:
    """Installed backends usable here (those of :data:`qpsolvers.available_solvers`)."""
    return sorted(qpsolvers.available_solvers)


def solve(problem: QPProblem, solver: str = DEFAULT_SOLVER, initvals: np.ndarray | None = None, **options) -> QPSolution:
    """Solve ``problem`` with backend ``solver``; never raises for an infeasible problem.

    Raises:
        NoSolutionFound: never; see :func:`solve_or_raise`.
        coop_marl.errors.CoopMarlError: for an unknown or uninstalled backend.
    """
    if solver == "daqp":
        return _solve_daqp(problem, initvals, **options)
    if solver not in qpsolvers.available_solvers:
        raise CoopMarlError(
            f"QP solver {solver!r} is not available; installed backends are {available_solvers()} "
            f"(pip install the backend, e.g. 'pip install qpsolvers[{solver}]')"
        )
    t0 = time.perf_counter()
    qp = qpsolvers.Problem(problem.P, problem.q, problem.G, problem.h, problem.A, problem.b, problem.lb, problem.ub)
    options = {**DEFAULT_OPTIONS.get(solver, {}), **options}
    if solver not in WARM_START_SOLVERS:
        initvals = None
    try:
        sol = qpsolvers.solve_problem(qp, solver=solver, initvals=initvals, **options)
    except Exception as e:  # a backend crash on a degenerate problem is a failed solve, not a crash
        return QPSolution(None, False, time.perf_counter() - t0, solver, f"{type(e).__name__}: {e}")
    elapsed = time.perf_counter() - t0
    found = bool(sol.found) and sol.x is not None and bool(np.all(np.isfinite(sol.x)))
    return QPSolution(np.asarray(sol.x) if found else None, found, elapsed, solver)


def solve_or_raise(problem: QPProblem, solver: str = DEFAULT_SOLVER, **options) -> np.ndarray:
    """Like :func:`solve` but returns x and raises :class:`NoSolutionFound` when there is none."""
    sol = solve(problem, solver, **options)
    if not sol.found:
        raise NoSolutionFound(f"{solver} found no solution {sol.detail}".strip())
    return sol.x


_DAQP_EXIT = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit", -5: "nonconvex", -6: "initial working set overdetermined"}


def _solve_daqp(problem: QPProblem, initvals=None, **options) -> QPSolution:
    import daqp

    t0 = time.perf_counter()
    n = len(problem.q)
    blocks, upper, lower, sense = [], [], [], []
    lb = problem.lb if problem.lb is not None else np.full(n, -1e30)
    ub = problem.ub if problem.ub is not None else np.full(n, 1e30)
    upper.append(ub)
    lower.append(lb)
    sense.append(np.zeros(n, dtype=np.int32))
    if problem.A is not None and len(problem.A):
        blocks.append(problem.A)
        upper.append(problem.b)
        lower.append(problem.b)
        sense.append(np.full(len(problem.b), 5, dtype=np.int32))
    if problem.G is not None and len(problem.G):
        blocks.append(problem.G)
        upper.append(problem.h)
        lower.append(np.full(len(problem.h), -1e30))
        sense.append(np.zeros(len(problem.h), dtype=np.int32))
    A = np.vstack(blocks) if blocks else np.zeros((0, n))
    kwargs = dict(options)
    if initvals is not None:
        kwargs["primal_start"] = np.ascontiguousarray(initvals, dtype=float)
    x, _, exitflag, _ = daqp.solve(
        np.ascontiguousarray(problem.P, dtype=float),
        np.ascontiguousarray(problem.q, dtype=float),
        np.ascontiguousarray(A, dtype=float),
        np.ascontiguousarray(np.concatenate(upper), dtype=float),
        np.ascontiguousarray(np.concatenate(lower), dtype=float),
        np.concatenate(sense),
        **kwargs,
    )
    elapsed = time.perf_counter() - t0
    found = exitflag == 1 and bool(np.all(np.isfinite(x)))
    return QPSolution(np.asarray(x) if found else None, found, elapsed, "daqp", _DAQP_EXIT.get(exitflag, str(exitflag)))
