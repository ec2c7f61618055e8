"""Eq. (1): the consensus Jacobian equality J_i θ̇_i = c0 · (weighted mean of known δ − δ_i),
and its observer form (``qp_observer``): the reference replaced by the arm's own estimate, plus
the estimate's feed-forward."""

from __future__ import annotations

import numpy as np

from .base import Equality, Term, Variant


def consensus_target(view, scale: float, reference: np.ndarray | None = None, received=None) -> np.ndarray:
    """scale · [(Σ_{j∈N̄(i)} A_ij δ_j + ρ_i r_d) / (Σ_{j∈N̄(i)} A_ij + ρ_i) − δ_i] [m], from the local view.

    N̄(i) holds i itself (A_ii = 1) and the graph neighbours whose δ_j the view received.
    ``reference``: what stands for r_d with weight 1 (None: the view's r_d if informed, else
    none); ``received``: the neighbours' δ_j to use (None: the view's, as received). Computed as (Σ_{j≠i} δ_j + ρ_i r_d − (w − 1) δ_i) / w with w the total weight, in
    one buffer: the same quantity in fewer numpy calls.
    """
    if reference is None and view.rho:
        reference = view.reference
    if received is None:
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


def predicted_deltas(view) -> dict[str, np.ndarray]:
    """Each neighbour's δ_j predicted over its message's age a_j [steps] with the reference
    motion the same message carries: δ_j + τ v̂_j + ½ τ² â_j, τ = a_j dt (``docs/network.md``)."""
    out = {}
    ages, estimates = view.neighbor_ages, view.neighbor_estimates
    for name, d in view.neighbor_deltas.items():
        age = ages[name]
        if age:
            tau = age * view.dt
            est = estimates[name]
            d = d + tau * est[1] + (0.5 * tau * tau) * est[2]
        out[name] = d
    return out


def observer_equality(view, c0: float, predict: bool = False):
    """``Equality(C = J_i, d)`` of ``qp_observer`` [m/s], with x̂_i = (r̂_i, v̂_i, â_i) the arm's
    reference estimate (:mod:`coop_marl.comm.observer`):

        d = v̂_i + (dt/2) â_i + c0 · [(Σ_{j∈N̄(i)} A_ij δ_j + r̂_i) / (Σ_{j∈N̄(i)} A_ij + 1) − δ_i]

    Eq. (1) with r_d replaced by r̂_i (every arm now has an estimate, ρ = 1) and the
    estimate's displacement over the coming period, v̂ + (dt/2) â, fed forward: with the
    equality met, δ_i(t + dt) = δ_i + dt·d tracks a reference of constant acceleration exactly.
    ``predict``: the δ_j predicted over their messages' ages (:func:`predicted_deltas`).
    """
    est = view.reference_estimate
    d = consensus_target(view, c0, est[0], predicted_deltas(view) if predict else None)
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

    def __init__(self, c0: float, predict: bool = False):
        self.c0, self.predict = c0, predict

    @classmethod
    def configure(cls, gains, variant: Variant):
        return cls(gains.c0, variant.predict) if variant.observer else None

    def __call__(self, view) -> Equality:
        return observer_equality(view, self.c0, self.predict)
