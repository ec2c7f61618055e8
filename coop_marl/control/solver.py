"""One call to solve a small dense QP with any backend: ``solve(problem, solver=...)``.

    minimise ½ xᵀ P x + qᵀ x   s.t.  A x = b,  G x ≤ h,  lb ≤ x ≤ ub

``daqp`` goes through its native API (bounds passed as simple bounds, optional primal start);
``osqp`` too when the caller keeps a ``workspace`` (a set-up solver per problem shape, updated
and warm-started); every other backend goes through :func:`qpsolvers.solve_problem`. Options
are passed through to the backend.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import daqp
import numpy as np
import qpsolvers

from ..errors import CoopMarlError

__all__ = ["DEFAULT_SOLVER", "QPProblem", "QPSolution", "available_solvers", "identity", "solve"]

#: The fastest backend that passes the tests, measured by ``coop-marl bench`` (its backends line).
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


@dataclass(slots=True, eq=False)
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


@dataclass(slots=True, eq=False)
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


def check_solver(solver: str) -> str:
    """``solver`` if it is an installed backend, else a CoopMarlError naming it and the installed
    ones (what a controller checks when it is built, not at its first step)."""
    if not isinstance(solver, str) or solver not in qpsolvers.available_solvers:
        raise CoopMarlError(
            f"QP solver {solver!r} is not available; installed backends are {available_solvers()} "
            f"(pip install the backend, e.g. 'pip install qpsolvers[{solver}]')"
        )
    return solver


def solve(problem: QPProblem, solver: str = DEFAULT_SOLVER, initvals: np.ndarray | None = None,
          workspace: dict | None = None, **options) -> QPSolution:
    """Solve ``problem`` with backend ``solver``; never raises for an infeasible problem.

    ``workspace``: a dict the caller keeps between solves of similar problems (one per arm);
    with it, ``daqp`` fills kept input buffers instead of allocating new ones, and ``osqp``
    runs natively, updating a set-up solver and warm-starting it.

    Raises:
        coop_marl.errors.CoopMarlError: for an unknown or uninstalled backend (no solution is
        not an error: ``found`` is False and ``detail`` says why).
    """
    if solver == "daqp":
        return _solve_daqp(problem, initvals, workspace, **options)
    if solver == "osqp" and workspace is not None:
        return _solve_osqp_native(problem, workspace, initvals, **options)
    check_solver(solver)
    t0 = time.perf_counter()
    parts = (problem.P, problem.q, problem.G, problem.h, problem.A, problem.b, problem.lb, problem.ub)
    qp = qpsolvers.Problem(*(None if a is None else _writable(a) for a in parts))  # some backends need writable buffers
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


_DAQP_EXIT = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit", -5: "nonconvex", -6: "initial working set overdetermined"}


def _solve_daqp(problem: QPProblem, initvals=None, workspace: dict | None = None, **options) -> QPSolution:
    """Native daqp: simple bounds first, then equality rows (sense 5), then inequality rows.

    daqp only reads its inputs (a test checks it), so the stacked rows and bounds go into
    buffers kept in ``workspace`` per problem shape, and the shared identity's writable twin
    stands in for the read-only identity the binding refuses.
    """
    t0 = time.perf_counter()
    n = len(problem.q)
    A, G = problem.A, problem.G
    n_eq = 0 if A is None else len(A)
    n_in = 0 if G is None else len(G)
    key = ("daqp", n, n_eq, n_in)
    buffers = None if workspace is None else workspace.get(key)
    if buffers is None:
        buffers = _daqp_buffers(n, n_eq, n_in)
        if workspace is not None:
            workspace[key] = buffers
    rows, upper, lower, sense = buffers
    upper[:n] = _POS_INF[n] if problem.ub is None else problem.ub
    lower[:n] = _NEG_INF[n] if problem.lb is None else problem.lb
    if n_eq:
        rows[:n_eq] = A
        upper[n : n + n_eq] = problem.b
        lower[n : n + n_eq] = problem.b
    if n_in:
        rows[n_eq:] = G
        upper[n + n_eq :] = problem.h
    P = problem.P
    if not P.flags.writeable:
        eyes = _EYES.get(n)
        P = eyes[1] if eyes is not None and eyes[0] is P else _writable(P)
    if initvals is not None:  # the binding copies ``sense`` before marking the start's active set
        options = {**options, "primal_start": np.ascontiguousarray(initvals, dtype=float)}
    x, _, exitflag, _ = daqp.solve(P, _writable(problem.q), rows, upper, lower, sense, **options)
    elapsed = time.perf_counter() - t0
    if exitflag == 1 and math.isfinite(x.dot(x)):  # a dot product is cheaper than isfinite().all()
        return QPSolution(x, True, elapsed, "daqp")
    return QPSolution(None, False, elapsed, "daqp", _DAQP_EXIT.get(exitflag, str(exitflag)))


def _daqp_buffers(n: int, n_eq: int, n_in: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows (n_eq + n_in, n), upper and lower bounds, and the constant sense of one problem shape."""
    lower = np.empty(n + n_eq + n_in)
    lower[n + n_eq :] = -_INF
    sense = np.zeros(n + n_eq + n_in, dtype=np.int32)
    sense[n : n + n_eq] = 5
    return np.empty((n_eq + n_in, n)), np.empty(n + n_eq + n_in), lower, sense


_EYES: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def identity(n: int) -> np.ndarray:
    """A shared read-only n×n identity (W = I in eq. 7, the projection's ½‖u − u_d‖²)."""
    eyes = _EYES.get(n)
    if eyes is None:
        eye = np.eye(n)
        eye.setflags(write=False)
        eyes = _EYES[n] = (eye, np.eye(n))  # with the writable twin handed to daqp, which only reads it
    return eyes[0]


class _Constant(dict):
    """n ↦ a read-only vector of n copies of ``value``, made once."""

    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def __missing__(self, n: int) -> np.ndarray:
        v = np.full(n, self.value)
        v.flags.writeable = False
        self[n] = v
        return v


_INF = 1e30  # daqp's "no bound"
_NEG_INF, _POS_INF = _Constant(-_INF), _Constant(_INF)


def _writable(a: np.ndarray) -> np.ndarray:
    """Writable, contiguous float64 (daqp's and quadprog's bindings refuse read-only buffers)."""
    if a.dtype == np.float64 and a.flags.writeable and a.flags.c_contiguous:
        return a
    return np.array(a, dtype=np.float64, order="C")


def _solve_osqp_native(problem: QPProblem, workspace: dict, initvals=None, **options) -> QPSolution:
    """Native OSQP kept set up in ``workspace`` per problem shape; later solves only update
    the numbers (dense blocks keep one sparsity pattern) and warm-start."""
    import osqp
    import scipy.sparse as sp

    t0 = time.perf_counter()
    n = len(problem.q)
    A_eq = problem.A if problem.A is not None else np.zeros((0, n))
    G = problem.G if problem.G is not None else np.zeros((0, n))
    rows = np.vstack([np.ones((1, n)), A_eq, G])  # column c: the box row c, then every dense row
    l = np.concatenate([_bound(problem.lb, n, -np.inf), problem.b if problem.b is not None else [], np.full(len(G), -np.inf)])
    u = np.concatenate([_bound(problem.ub, n, np.inf), problem.b if problem.b is not None else [], problem.h if problem.h is not None else []])
    Px = np.asarray(problem.P, float).T[np.tril_indices(n)]  # P's upper triangle, column by column
    key = ("osqp", n, len(A_eq), len(G))
    entry = workspace.get(key)
    if entry is None:
        k = rows.shape[0]
        indices = np.concatenate([np.r_[c, n + np.arange(k - 1)] for c in range(n)]).astype(np.int64)
        A_csc = sp.csc_matrix((rows.T.ravel(), indices, np.arange(0, n * k + 1, k)), shape=(n + k - 1, n))
        solver = osqp.OSQP()
        settings = {**DEFAULT_OPTIONS["osqp"], "verbose": False, "warm_starting": True, **options}
        solver.setup(P=_full_upper(n, Px), q=np.asarray(problem.q, float), A=A_csc, l=l, u=u, **settings)
        workspace[key] = solver
    else:
        solver = entry
        solver.update(q=np.asarray(problem.q, float), l=l, u=u, Px=Px, Ax=rows.T.ravel())
        if initvals is not None:
            solver.warm_start(x=np.asarray(initvals, float))
    res = solver.solve(raise_error=False)
    elapsed = time.perf_counter() - t0
    x = res.x
    found = res.info.status_val == 1 and x is not None and bool(np.all(np.isfinite(x)))
    return QPSolution(np.array(x) if found else None, found, elapsed, "osqp", str(res.info.status))


def _bound(b, n, default):
    return np.full(n, default) if b is None else np.asarray(b, float)


def _full_upper(n: int, values: np.ndarray):
    """n×n CSC of the upper triangle with every entry stored (explicit zeros kept)."""
    import scipy.sparse as sp

    cols = [np.arange(c + 1) for c in range(n)]
    indices = np.concatenate(cols).astype(np.int64)
    indptr = np.concatenate([[0], np.cumsum([len(c) for c in cols])]).astype(np.int64)
    return sp.csc_matrix((np.asarray(values, float), indices, indptr), shape=(n, n))
