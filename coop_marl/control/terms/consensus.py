"""Eq. (1): the consensus Jacobian equality J_i θ̇_i = c0 · (weighted mean of known δ − δ_i)."""

from __future__ import annotations

import numpy as np

from .base import Equality


def consensus_target(view, scale: float = 1.0) -> np.ndarray:
    """scale · [(Σ_{j∈N̄(i)} A_ij δ_j + ρ_i r_d) / (Σ_{j∈N̄(i)} A_ij + ρ_i) − δ_i] [m], from the local view.

    N̄(i) holds i itself (A_ii = 1) and the graph neighbours whose δ_j the view received.
    Computed as (Σ_{j≠i} δ_j + ρ_i r_d − (w − 1) δ_i) / w with w the total weight, in one
    buffer: the same quantity in fewer numpy calls.
    """
    received = view.neighbor_deltas
    weight = 1.0 + len(received) + (1.0 if view.rho else 0.0)
    total = view.delta * (1.0 - weight)
    for d in received.values():
        total += d
    if view.rho:
        total += view.reference
    total *= scale / weight
    return total


def consensus_equality(view, c0: float, feedforward: bool = False):
    """``Equality(C = J_i, d = c0 · consensus_target + ρ_i ṙ_d [if feedforward])`` [m/s]."""
    d = consensus_target(view, c0)
    if feedforward and view.rho:
        d += view.reference_velocity
    return Equality(view.jacobian, d)
