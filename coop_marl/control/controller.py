"""The patent's distributed QP controller (SPEC §2, eqs. 7–9), one arm at a time.

    minimise ½ xᵀx − c1 (∂μ/∂θ)ᵀx   s.t.  J x = d (eq. 1),  B x ≤ e (eq. 3),  ξ⁻ ≤ x ≤ ξ⁺ (eqs. 4–5)

with x = θ̇_i. When the equality cannot be met inside the box and the obstacle rows, the
controller solves the elastic form — the equality moved into the objective with weight λ,
½ xᵀx + qᵀx + ½ λ ‖J x − d‖² — and reports ``"elastic"`` and the slack ‖J x − d‖. If even
that has no solution (obstacle rows that contradict the box), it returns the command nearest
to zero inside the box and reports ``"failed"``. It never raises for a bad state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..specs import GainSpec
from .solver import DEFAULT_SOLVER, QPProblem, solve
from .terms import (
    Box,
    Equality,
    Inequality,
    Objective,
    consensus_equality,
    joint_box,
    manipulability_objective,
    observer_equality,
    obstacle_inequality,
)

__all__ = ["QP_STATUS", "DistributedQP", "QPReport", "QPTerms"]

Status = Literal["optimal", "elastic", "failed"]
#: ``info["qp_status"]`` is the index of the status in this tuple (infos stay numeric, as
#: TorchRL and vectorised clients need): 0 optimal, 1 elastic, 2 failed.
QP_STATUS: tuple[Status, ...] = ("optimal", "elastic", "failed")

#: Backends warm-started unless the caller says otherwise (measured by ``coop-marl bench``).
WARM_BY_DEFAULT = frozenset({"osqp"})


@dataclass(slots=True, eq=False)
class QPTerms:
    """The stacked pieces of one arm's QP."""

    objective: Objective
    equality: Equality
    inequality: Inequality
    box: Box


@dataclass(slots=True)
class QPReport:
    """What one solve did: status, slack ‖J x − d‖ [m/s], time in the solver [s], backend.

    :meth:`info` is what reaches ``info[agent]``: the status as its code in :data:`QP_STATUS`."""

    status: Status
    slack: float
    solve_time: float
    solver: str

    def info(self) -> dict[str, float | str]:
        return {"qp_status": QP_STATUS.index(self.status), "qp_slack": self.slack, "qp_solve_time": self.solve_time}


@dataclass
class DistributedQP:
    """Arm i's controller: builds the terms from its local view, stacks them, solves.

    Args:
        gains: c0, c1, κ1, ε, κ2, d_s, d_influence, λ (SPEC §2).
        feedforward: add ρ_i ṙ_d to eq. (1) for informed arms.
        observer: use eq. (1)'s observer form, towards the arm's reference estimate with its
            feed-forward (:func:`coop_marl.control.terms.observer_equality`); ``feedforward``
            then has no effect.
        solver: any backend of :func:`coop_marl.solver.available_solvers`.
        warm_start: start each solve from the previous command; None: only where it pays
            (osqp; daqp on these 7-variable problems is 2 µs slower with a primal start).
        solver_options: passed through to the backend.
    """

    gains: GainSpec
    feedforward: bool = False
    solver: str = DEFAULT_SOLVER
    warm_start: bool | None = None
    observer: bool = False
    solver_options: dict = field(default_factory=dict)
    _last: np.ndarray | None = field(default=None, init=False, repr=False)
    _workspace: dict = field(default_factory=dict, init=False, repr=False)

    def terms(self, view) -> QPTerms:
        g = self.gains
        return QPTerms(
            manipulability_objective(view, g.c1, g.manipulability),
            observer_equality(view, g.c0) if self.observer else consensus_equality(view, g.c0, self.feedforward),
            obstacle_inequality(view, g.kappa2, g.d_safe, g.d_influence),
            joint_box(view, g.kappa1, g.epsilon),
        )

    def command(self, view) -> tuple[np.ndarray, QPReport]:
        """Joint-velocity command [rad/s] for this view, and the report of the solve."""
        t = self.terms(view)
        ineq, box = t.inequality, t.box
        G, h = (ineq.G, ineq.h) if len(ineq.h) else (None, None)
        warm = self.warm_start if self.warm_start is not None else self.solver in WARM_BY_DEFAULT
        init = self._last if warm else None
        strict = QPProblem(t.objective.P, t.objective.q, t.equality.C, t.equality.d, G, h, box.lower, box.upper)
        sol = solve(strict, self.solver, init, self._workspace, **self.solver_options)
        solve_time = sol.solve_time
        status: Status = "optimal"
        if not sol.found:
            lam = self.gains.slack_weight
            C, d = t.equality.C, t.equality.d
            elastic = QPProblem(t.objective.P + lam * C.T @ C, t.objective.q - lam * C.T @ d, None, None, G, h, box.lower, box.upper)
            sol = solve(elastic, self.solver, init, self._workspace, **self.solver_options)
            solve_time += sol.solve_time
            status = "elastic"
        if sol.found:
            x = sol.x.clip(box.lower, box.upper)  # solver round-off (daqp: one ulp, rarely)
        else:
            x = np.minimum(np.maximum(0.0, box.lower), box.upper)
            status = "failed"
        self._last = x
        slack = 0.0
        if status != "optimal":
            r = t.equality.C @ x - t.equality.d
            slack = float(np.sqrt(r @ r))
        return x, QPReport(status, slack, solve_time, sol.solver)

    def reset(self) -> None:
        self._last = None
        self._workspace.clear()
