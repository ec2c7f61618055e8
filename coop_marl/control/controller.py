"""The patent's distributed QP controller (``docs/maths.md``, eqs. 7–9), one arm at a time.

    minimise ½ xᵀx − c1 (∂μ/∂θ)ᵀx   s.t.  J x = d (eq. 1),  B x ≤ e (eq. 3),  ξ⁻ ≤ x ≤ ξ⁺ (eqs. 4–5)

with x = θ̇_i: the stack of whatever terms (:mod:`coop_marl.control.terms`) the gains switch on;
those four with the default gains. When the equality cannot be met inside the box and the obstacle rows, the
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
from .solver import DEFAULT_SOLVER, QPProblem, identity, solve
from .terms import Box, Equality, Inequality, Objective, Term, Variant, configured_terms

__all__ = ["QP_STATUS", "DistributedQP", "QPReport", "QPTerms", "stack"]

Status = Literal["optimal", "elastic", "failed"]
#: ``info["qp_status"]`` is the index of the status in this tuple (infos stay numeric, as
#: TorchRL and vectorised clients need): 0 optimal, 1 elastic, 2 failed.
QP_STATUS: tuple[Status, ...] = ("optimal", "elastic", "failed")

#: Backends warm-started unless the caller says otherwise (measured by ``coop-marl bench``).
WARM_BY_DEFAULT = frozenset({"osqp"})


@dataclass(slots=True, eq=False)
class QPTerms:
    """The stacked pieces of one arm's QP (``equality`` None when no term adds one)."""

    objective: Objective
    equality: Equality | None
    inequality: Inequality
    box: Box


def stack(terms: tuple[Term, ...], view) -> QPTerms:
    """Every term's matrices for ``view``, stacked: objectives added, equality and inequality rows
    stacked, boxes intersected. Without an objective term the objective is ½‖x‖²; without a box,
    the view's velocity limits. One term of a kind is passed on as it is (no copy)."""
    objective = equality = inequality = box = None
    for term in terms:
        part = term(view)
        kind = term.kind
        if kind == "objective":
            objective = part if objective is None else Objective(objective.P + part.P, objective.q + part.q)
        elif kind == "equality":
            equality = part if equality is None else Equality(np.vstack([equality.C, part.C]), np.concatenate([equality.d, part.d]))
        elif kind == "inequality":
            inequality = part if inequality is None else Inequality(np.vstack([inequality.G, part.G]),
                                                                    np.concatenate([inequality.h, part.h]))
        else:
            box = part if box is None else Box(np.maximum(box.lower, part.lower), np.minimum(box.upper, part.upper))
    if objective is None or inequality is None or box is None:
        m = len(view.q)
        if objective is None:
            objective = Objective(identity(m), np.zeros(m))
        if inequality is None:
            inequality = Inequality(np.zeros((0, m)), np.zeros(0))
        if box is None:
            box = Box(-view.velocity_limits, view.velocity_limits)
    return QPTerms(objective, equality, inequality, box)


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
        gains: c0, c1, κ1, ε, κ2, d_s, d_influence, λ (``docs/maths.md``).
        feedforward: add ρ_i ṙ_d to eq. (1) for informed arms.
        observer: use eq. (1)'s observer form, towards the arm's reference estimate with its
            feed-forward (:func:`coop_marl.control.terms.observer_equality`); ``feedforward``
            then has no effect.
        solver: any backend of :func:`coop_marl.control.solver.available_solvers`.
        warm_start: start each solve from the previous command; None: only where it pays
            (osqp; daqp is slower with a primal start on these small problems, ``coop-marl bench``).
        solver_options: passed through to the backend.
        terms: the terms to stack (None: every registered term the gains and the variant
            switch on, :func:`~coop_marl.control.terms.configured_terms`).
    """

    gains: GainSpec
    feedforward: bool = False
    solver: str = DEFAULT_SOLVER
    warm_start: bool | None = None
    observer: bool = False
    solver_options: dict = field(default_factory=dict)
    terms: tuple[Term, ...] | None = None
    _last: np.ndarray | None = field(default=None, init=False, repr=False)
    _one_each: tuple | None = field(default=None, init=False, repr=False)
    _workspace: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.terms is None:
            self.terms = configured_terms(self.gains, Variant(self.observer, self.feedforward))
        else:
            self.terms = tuple(self.terms)
        # one term of each kind (the patent's QP): called straight, without the stacking loop
        by_kind = {t.kind: t for t in self.terms}
        self._one_each = (tuple(by_kind[k] for k in ("objective", "equality", "inequality", "box"))
                          if len(by_kind) == len(self.terms) == 4 else None)

    def stacked(self, view) -> QPTerms:
        """This controller's terms for ``view``, stacked (:func:`stack`)."""
        if self._one_each is not None:
            o, e, i, b = self._one_each
            return QPTerms(o(view), e(view), i(view), b(view))
        return stack(self.terms, view)

    def command(self, view) -> tuple[np.ndarray, QPReport]:
        """Joint-velocity command [rad/s] for this view, and the report of the solve."""
        t = self.stacked(view)
        ineq, box, eq = t.inequality, t.box, t.equality
        G, h = (ineq.G, ineq.h) if len(ineq.h) else (None, None)
        warm = self.warm_start if self.warm_start is not None else self.solver in WARM_BY_DEFAULT
        init = self._last if warm else None
        C, d = (eq.C, eq.d) if eq is not None else (None, None)
        strict = QPProblem(t.objective.P, t.objective.q, C, d, G, h, box.lower, box.upper)
        sol = solve(strict, self.solver, init, self._workspace, **self.solver_options)
        solve_time = sol.solve_time
        status: Status = "optimal"
        if not sol.found and eq is not None:
            lam = self.gains.slack_weight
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
        if status != "optimal" and eq is not None:
            r = C @ x - d
            slack = float(np.sqrt(r @ r))
        return x, QPReport(status, slack, solve_time, sol.solver)

    def reset(self) -> None:
        self._last = None
        self._workspace.clear()
