"""Eq. (1): the consensus Jacobian equality J_i θ̇_i = c0 · (weighted mean of known δ − δ_i),
and its observer form (``qp_observer``): the reference replaced by the arm's own estimate, plus
the estimate's feed-forward."""

from __future__ import annotations

import numpy as np

from .base import Equality, Term, Variant


def consensus_target(view, scale: float, reference: np.ndarray | None = None) -> np.ndarray:
    """scale · [(Σ_{j∈N̄(i)} A_ij δ_j + ρ_i r_d) / (Σ_{j∈N̄(i)} A_ij + ρ_i) − δ_i] [m], from the local view.

    N̄(i) holds i itself (A_ii = 1) and the graph neighbours whose δ_j the view received.
    ``reference``: what stands for r_d with weight 1 (None: the view's r_d if informed, else
    none). Computed as (Σ_{j≠i} δ_j + ρ_i r_d − (w − 1) δ_i) / w with w the total weight, in
    one buffer: the same quantity in fewer numpy calls.
    """
    if reference is None and view.rho:
        reference = view.reference
    received = view.neighbor_deltas
    weight = 1.0 + len(received) + (1.0 if reference is not None else 0.0)
    total = view.delta * (1.0 - weight)
    for d in received.values():
        total += d
    if reference is not None:
        total += reference
    total *= scale / weight
    return total


def consensus_equality(view, c0: float, feedforward: bool = False):
    """``Equality(C = J_i, d = c0 · consensus_target + ρ_i ṙ_d [if feedforward])`` [m/s]."""
    d = consensus_target(view, c0)
    if feedforward and view.rho:
        d += view.reference_velocity
    return Equality(view.jacobian, d)


def observer_equality(view, c0: float):
    """``Equality(C = J_i, d)`` of ``qp_observer`` [m/s], with x̂_i = (r̂_i, v̂_i, â_i) the arm's
    reference estimate (:mod:`coop_marl.control.observer`):

        d = v̂_i + (dt/2) â_i + c0 · [(Σ_{j∈N̄(i)} A_ij δ_j + r̂_i) / (Σ_{j∈N̄(i)} A_ij + 1) − δ_i]

    Eq. (1) with r_d replaced by r̂_i (every arm now has an estimate, ρ = 1) and the
    estimate's displacement over the coming period, v̂ + (dt/2) â, fed forward: with the
    equality met, δ_i(t + dt) = δ_i + dt·d tracks a reference of constant acceleration exactly.
    """
    est = view.reference_estimate
    d = consensus_target(view, c0, est[0])
    d += est[1]
    d += (0.5 * view.dt) * est[2]
    return Equality(view.jacobian, d)


class Consensus(Term):
    """Eq. (1) as the patent writes it (with ρ_i ṙ_d when the variant asks for feed-forward)."""

    name, kind = "consensus", "equality"

    def __init__(self, c0: float, feedforward: bool = False):
        self.c0, self.feedforward = c0, feedforward

    @classmethod
    def configure(cls, gains, variant: Variant):
        return None if variant.observer else cls(gains.c0, variant.feedforward)

    def __call__(self, view) -> Equality:
        return consensus_equality(view, self.c0, self.feedforward)


class ObserverConsensus(Term):
    """Eq. (1) towards the arm's reference estimate (``qp_observer``)."""

    name, kind = "observer_consensus", "equality"

    def __init__(self, c0: float):
        self.c0 = c0

    @classmethod
    def configure(cls, gains, variant: Variant):
        return cls(gains.c0) if variant.observer else None

    def __call__(self, view) -> Equality:
        return observer_equality(view, self.c0)
