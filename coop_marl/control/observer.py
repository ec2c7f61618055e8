"""A neighbour-only observer of the reference (beyond the patent; SPEC §2, paragraph [0037]).

Eq. (1) pulls δ_i towards what arm i knows, so an arm with ρ_i = 0 never learns ṙ_d and lags a
moving reference. Here each arm keeps x̂_i = (r̂_i, v̂_i, â_i), its estimate of the reference
point's position [m], velocity [m/s] and acceleration [m/s²], and exchanges it with its graph
neighbours beside δ_i. One control period dt [s]:

    p_i = F x̂_i,   F = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]]      constant-acceleration prediction
    x̂_i ← p_i + g · Σ_j A_ij (F x̃_j − p_i) / (1 + Σ_j A_ij)          ρ_i = 0 (j ≠ i)
    x̂_i ← (r_d, ṙ_d, (ṙ_d − ṙ_d⁻) / dt)                             ρ_i = 1: the arm measures r_d, ṙ_d

x̃_j is neighbour j's estimate as it arrives (the env's message path: delay, noise and dropped
links apply to it as to δ_j); ṙ_d⁻ is the previous period's ṙ_d. An arm outside the system
knows nothing: its estimate is (δ_i, 0, 0), which is also every uninformed arm's start.

Stability. With the informed arms exact, the error e = x̂ − x of the uninformed ones obeys
e ← (M ⊗ F) e + w, M = I − g (I + D)⁻¹ L_u, where L_u is the graph Laplacian restricted to the
uninformed arms, D their degrees, and w the model error of F (the reference's jerk, O(dt³)).
F's eigenvalues are all 1, so the observer is stable iff |1 − g λ| < 1 for every eigenvalue λ
of (I + D)⁻¹ L_u; those lie in (0, 2) on a connected graph with an informed arm, so any
0 < g ≤ 1 is stable on every graph and g < 2 / λ_max is the exact bound
(:func:`coop_marl.task.topology.observer_modes`, checked when a scenario loads).

The controller (``qp_observer``, :func:`coop_marl.control.terms.consensus.observer_equality`)
then commands J_i θ̇_i = v̂_i + (dt/2) â_i + c0 · (consensus towards r̂_i and the δ_j).
"""

from __future__ import annotations

import numpy as np

__all__ = ["initial_estimate", "observer_step"]


def initial_estimate(delta: np.ndarray) -> np.ndarray:
    """(N, 3, 3) estimates of arms that know nothing yet: rows (r̂, v̂, â) = (δ_i, 0, 0)."""
    est = np.zeros((len(delta), 3, 3))
    est[:, 0] = delta
    return est


def predict(est: np.ndarray, dt: float) -> np.ndarray:
    """F x̂ for (N, 3, 3) estimates (rows r̂, v̂, â): one period of constant acceleration."""
    out = est.copy()
    out[:, 0] += dt * est[:, 1] + 0.5 * dt * dt * est[:, 2]
    out[:, 1] += dt * est[:, 2]
    return out


def observer_step(est: np.ndarray, received: np.ndarray, A_off: np.ndarray, gain: float, dt: float) -> np.ndarray:
    """One consensus step of every arm's estimate from its own and its neighbours' (as received).

    Args:
        est: (N, 3, 3) the arms' own estimates (r̂, v̂, â) of the previous period.
        received: (N, 3, 3) the estimates as their neighbours received them.
        A_off: (N, N) weight matrix without its diagonal (A − I): who hears whom now.
        gain: g, the step's consensus weight.
        dt: the control period [s].

    Returns the uninformed arms' update; the caller sets the rows of informed and absent arms.
    Row i reads only rows j with A_off[i, j] ≠ 0 of ``received``.
    """
    own = predict(est, dt)
    heard = predict(received, dt)
    degree = A_off.sum(axis=1)
    n = len(est)
    pull = (A_off @ heard.reshape(n, 9)).reshape(n, 3, 3) - degree[:, None, None] * own
    return own + (gain / (1.0 + degree))[:, None, None] * pull
