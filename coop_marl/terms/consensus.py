"""Eq. (1): the consensus Jacobian equality J_i θ̇_i = c0 · (weighted mean of known δ − δ_i)."""

from __future__ import annotations

import numpy as np

from .base import Equality


def consensus_target(view) -> np.ndarray:
    """(Σ_{j∈N̄(i)} A_ij δ_j + ρ_i r_d) / (Σ_{j∈N̄(i)} A_ij + ρ_i) − δ_i [m], from the local view.

    N̄(i) holds i itself (A_ii = 1) and the graph neighbours whose δ_j the view received.
    """
    total = view.delta.copy()
    weight = 1.0
    for d in view.neighbor_deltas.values():
        total += d
        weight += 1.0
    if view.rho:
        total += view.reference
        weight += 1.0
    return total / weight - view.delta


def consensus_equality(view, c0: float, feedforward: bool = False):
    """``Equality(C = J_i, d = c0 · consensus_target + ρ_i ṙ_d [if feedforward])`` [m/s]."""
    d = c0 * consensus_target(view)
    if feedforward and view.rho:
        d = d + view.reference_velocity
    return Equality(view.jacobian, d)
