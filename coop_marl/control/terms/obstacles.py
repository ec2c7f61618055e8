"""Eq. (3): velocity-damper rows B θ̇ ≤ e for every obstacle point within the influence distance.

For a closest pair at distance d with unit normal n (from the obstacle to the arm point),
point Jacobian J_c and obstacle velocity v, require ḋ = nᵀ(J_c θ̇ − v) ≥ −κ2 (d − d_s):

    −nᵀ J_c θ̇ ≤ κ2 (d − d_s) − nᵀ v
"""

from __future__ import annotations

import numpy as np

from .base import Inequality, Term, Variant, memoised


def obstacle_inequality(view, kappa2: float, d_safe: float, d_influence: float | None = None):
    """``Inequality(G, h)``, one row per obstacle point closer than ``d_influence`` [m].

    Points on links that no joint moves (the base) give no row: the arm cannot act on them.
    """
    return memoised(view, ("obstacles", kappa2, d_safe, d_influence), _rows, kappa2, d_safe, d_influence)


def _rows(view, kappa2: float, d_safe: float, d_influence: float | None):
    m = len(view.q)
    rows, rhs = [], []
    for p in view.obstacle_points:
        if d_influence is not None and p.distance >= d_influence:
            continue
        g = -(p.normal @ p.jacobian)
        if not np.any(g):
            continue
        rows.append(g)
        rhs.append(kappa2 * (p.distance - d_safe) - p.normal @ p.velocity)
    if not rows:
        return Inequality(_empty_rows(m), _EMPTY_RHS)
    G, h = np.array(rows), np.array(rhs)
    G.flags.writeable = h.flags.writeable = False  # shared by the QP and the projection of the step
    return Inequality(G, h)


_EMPTY_RHS = np.zeros(0)
_EMPTY_RHS.flags.writeable = False
_EMPTY: dict[int, np.ndarray] = {}


def _empty_rows(m: int) -> np.ndarray:
    """A shared read-only (0, m) array: no obstacle nearby is the common case."""
    if m not in _EMPTY:
        _EMPTY[m] = np.zeros((0, m))
        _EMPTY[m].flags.writeable = False
    return _EMPTY[m]


class Obstacles(Term):
    """Eq. (3)'s velocity-damper rows; the safety projection stacks them too."""

    name, kind, safety = "obstacles", "inequality", True

    def __init__(self, kappa2: float, d_safe: float, d_influence: float | None = None):
        self.kappa2, self.d_safe, self.d_influence = kappa2, d_safe, d_influence

    @classmethod
    def configure(cls, gains, variant: Variant):
        return cls(gains.kappa2, gains.d_safe, gains.d_influence)

    def __call__(self, view) -> Inequality:
        return obstacle_inequality(view, self.kappa2, self.d_safe, self.d_influence)
