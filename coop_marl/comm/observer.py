"""A neighbour-only observer of the reference (beyond the patent, after its paragraph [0037]; ``docs/maths.md``).

Eq. (1) pulls δ_i towards what arm i knows, so an arm with ρ_i = 0 never learns ṙ_d and lags a
moving reference. Here each arm keeps x̂_i = (r̂_i, v̂_i, â_i), its estimate of the reference
point's position [m], velocity [m/s] and acceleration [m/s²], and exchanges it with its graph
neighbours beside δ_i. One control period dt [s]:

    p_i = F x̂_i,   F = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]]      constant-acceleration prediction
    x̂_i ← p_i + g · Σ_j A_ij (F x̃_j − p_i) / (1 + Σ_j A_ij)          ρ_i = 0 (j ≠ i)
    x̂_i ← (r_d, ṙ_d, (ṙ_d − ṙ_d⁻) / dt)                             ρ_i = 1: the arm measures r_d, ṙ_d

x̃_j is neighbour j's estimate as it arrives (the env's message channel,
:mod:`coop_marl.comm.channel`: delay, loss, noise and dropped links apply to it as to δ_j); the
channel-aware form predicts it over its age instead, F(τ) x̃_j (``docs/network.md``); ṙ_d⁻ is the previous period's ṙ_d. An arm outside the system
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

import math

import numpy as np

from ..sim.kernels import numba

__all__ = ["RELAY_VALUES", "SAMPLE", "advance", "advance_numpy", "initial_estimate", "observer_step", "predict", "relay", "taylor", "differences", "HIGH"]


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


def advance(est, heard, index, ages, slot_mask, gain, dt, informed, active, delta, r_d, v_d, accel) -> np.ndarray:
    """Every arm's next estimate, (N, 3, 3): :func:`observer_step` over each arm's neighbour
    slots, then the informed arms' measurement (r_d, ṙ_d, ``accel``) and the absent arms'
    (δ_i, 0, 0).

    Args:
        est: (N, 3, 3) the arms' estimates of the previous period.
        heard: (R, 3, 3) the estimates the messages held then, one per row (per sender on the
            ideal channel, per link on the others; :class:`~coop_marl.comm.channel.Channel`).
        index: (N, D) the row of ``heard`` each arm's neighbour slot reads.
        ages: (R,) those messages' ages then [steps], or None: every message taken as sent in
            the previous period (the ideal-channel form). Given, neighbour j's estimate is
            predicted over its age to now, F(τ) x̃_j with τ = (age + 1) dt: the channel-aware
            observer (``docs/network.md``).
        slot_mask: (N, D) the used slots.

    One compiled pass when numba is there (a dozen numpy calls on 3×3 blocks cost several
    times the loop); :func:`advance_numpy` is the reference and the tests compare the two.
    """
    out = np.empty_like(est)
    r_d, v_d, accel = r_d.reshape(-1, 3), v_d.reshape(-1, 3), accel.reshape(-1, 3)  # one reference, or each arm's
    if _advance_loop is not None:
        _advance_loop(est, heard, index, _NO_AGES if ages is None else ages, ages is not None, slot_mask, gain, dt, informed,
                      active, delta, r_d, v_d, accel, out)
        return out
    return advance_numpy(est, heard, index, ages, slot_mask, gain, dt, informed, active, delta, r_d, v_d, accel)


_NO_AGES = np.zeros(1, dtype=np.int64)


def advance_numpy(est, heard, index, ages, slot_mask, gain, dt, informed, active, delta, r_d, v_d, accel) -> np.ndarray:
    """The numpy reference of :func:`advance`."""
    held = heard[index]
    tau = np.full(slot_mask.shape, dt) if ages is None else (ages[index] + 1) * dt
    predicted = held.copy()
    predicted[:, :, 0] += tau[..., None] * held[:, :, 1] + (0.5 * tau * tau)[..., None] * held[:, :, 2]
    predicted[:, :, 1] += tau[..., None] * held[:, :, 2]
    own = predict(est, dt)
    degree = slot_mask.sum(axis=1)
    pull = (predicted * slot_mask[:, :, None, None]).sum(axis=1) - degree[:, None, None] * own
    out = own + (gain / (1.0 + degree))[:, None, None] * pull
    out[~active] = initial_estimate(delta[~active])
    truth = np.stack(np.broadcast_arrays(r_d.reshape(-1, 3), v_d.reshape(-1, 3), accel.reshape(-1, 3)), axis=1)
    out[informed] = truth[informed] if len(truth) == len(out) and len(out) > 1 else truth[0]
    return out


def _advance(est, heard, index, ages, aged, slot_mask, gain, dt, informed, active, delta, r_d, v_d, accel, out):
    n, width = slot_mask.shape
    h = 0.5 * dt * dt
    per_arm = r_d.shape[0] > 1
    for i in range(n):
        if informed[i]:
            ri = i if per_arm else 0
            for a in range(3):
                out[i, 0, a], out[i, 1, a], out[i, 2, a] = r_d[ri, a], v_d[ri, a], accel[ri, a]
            continue
        if not active[i]:
            for a in range(3):
                out[i, 0, a], out[i, 1, a], out[i, 2, a] = delta[i, a], 0.0, 0.0
            continue
        degree = 0
        for k in range(width):
            if slot_mask[i, k]:
                degree += 1
        w = gain / (1.0 + degree)
        for a in range(3):
            p0 = est[i, 0, a] + dt * est[i, 1, a] + h * est[i, 2, a]
            p1 = est[i, 1, a] + dt * est[i, 2, a]
            p2 = est[i, 2, a]
            s0 = s1 = s2 = 0.0
            for k in range(width):
                if slot_mask[i, k]:
                    r = index[i, k]
                    tau, hk = dt, h
                    if aged:
                        tau = (ages[r] + 1) * dt
                        hk = 0.5 * tau * tau
                    s0 += heard[r, 0, a] + tau * heard[r, 1, a] + hk * heard[r, 2, a] - p0
                    s1 += heard[r, 1, a] + tau * heard[r, 2, a] - p1
                    s2 += heard[r, 2, a] - p2
            out[i, 0, a] = p0 + w * s0
            out[i, 1, a] = p1 + w * s1
            out[i, 2, a] = p2 + w * s2


_advance_loop = numba.njit(cache=True, nogil=True)(_advance) if numba is not None else None


#: the derivatives above the acceleration an estimate carries where it relays: jerk, snap, crackle, pop
HIGH = 4
#: the relay's columns after a message's 12 values: the ``HIGH`` derivative rows and the sample's step + 1 (0: none)
RELAY_VALUES = 3 * HIGH + 1
#: the relay's sample column in a message row
SAMPLE = 12 + 3 * HIGH


def taylor(state: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(…, K, 3) states (r, v, a, j, …: K rows of derivatives) carried over ``tau`` (…,) [s] by
    their Taylor series: row m becomes Σ_{k ≥ m} τ^(k−m)/(k−m)! · row k. Exact for a polynomial
    reference of degree < K."""
    t = np.asarray(tau, dtype=float)[..., None]
    k_max = state.shape[-2]
    out = state.copy()
    for m in range(k_max - 1):
        f = np.ones_like(t)
        for k in range(m + 1, k_max):
            f = f * t / (k - m)
            out[..., m, :] += f * state[..., k, :]
    return out


#: the relay's kink test: a derivative that moves by more than this share of its recent peak in
#: one step was not smooth there (a waypoint's corner), and the differences above it are not used
KINK = 0.5
#: how fast a derivative's recent peak is forgotten [s]
PEAK_MEMORY = 2.0


def differences(measured: np.ndarray, last, dt: float):
    """An informed arm's sample (r_d, ṙ_d, a, j, …; 3 + HIGH rows) from ``measured`` = (r_d, ṙ_d, a)
    and its previous one: each derivative above a the backward difference of the one below.

    ``last``: the previous (sample, peaks, known) or None after a reset. ``known``: how many of
    the rows from a up the history gives; a row the history does not give, or one above a kink
    (a row moving by more than ``KINK`` of its recent peak in one step: its differences would
    spike and the extrapolation with them throw the estimate away), is 0. Returns (sample,
    peaks, known)."""
    out = np.zeros((3 + HIGH, 3))
    out[:3] = measured
    prev, peaks, known = last if last is not None else (None, np.zeros(3 + HIGH), 0)
    for k in range(3, 3 + HIGH):
        if prev is not None and known >= k - 1:
            out[k] = (out[k - 1] - prev[k - 1]) / dt
    known = min(known + 1, 1 + HIGH) if prev is not None else 0
    size = np.abs(out).max(axis=1)
    if prev is not None:
        for m in range(1, 2 + HIGH):  # row m moved by |row m+1|·dt (a: by ṙ_d's change)
            moved = np.abs(out[m] - prev[m]).max()
            if peaks[m] > 0 and moved > KINK * peaks[m] and known > m - 1:
                known = m - 1
                break
    out[2 + known:] = 0.0
    peaks = np.maximum(size, peaks * math.exp(-dt / PEAK_MEMORY))
    return out, peaks, known


def relay(est, high, sample, heard, index, ages, slot_mask, dt, t, informed, active, delta, measurement, horizon, fallback):
    """``qp_aware``'s observer on a channel that makes messages late: every arm relays the
    freshest sample of the reference it knows (``docs/network.md``, "The relay").

    An informed arm's sample is its measurement now (r_d, ṙ_d and the reference's acceleration
    and higher derivatives by backward differences of ṙ_d: :func:`differences`); every other
    arm takes, of its own sample and the samples its neighbours' messages carry, the one
    measured last, and carries it to now with its Taylor series (:func:`taylor`):
    x̂_i = T(τ) x̃_k with τ the time since the message (own: dt). No estimate is averaged with
    another, so a neighbour's estimate error is not fed back through the prediction, which is
    what kept the averaging observer's steady lag under delay.

    Args:
        est, high, sample: the previous period's estimates (N, 3, 3), their higher rows
            (N, HIGH, 3) and their samples' steps + 1 (N,) int (0: no sample).
        heard, index, ages, slot_mask: the messages held (R, 12 + RELAY_VALUES), the row of
            each neighbour slot (N, D), the rows' ages [steps] (R,) and the used slots (N, D).
        t: this step [1, 2, …]; ``measurement``: (3 + HIGH, 3) what an informed arm measures now.
        horizon: the oldest sample an arm relays [steps]; an arm without one younger takes
            ``fallback`` (N, 3, 3), the averaging observer's step, and relays none.

    Returns (est, high, sample) of this period.
    """
    n = len(est)
    own = np.concatenate([est, high], axis=1)  # (N, 3 + HIGH, 3)
    cand = np.where(slot_mask, heard[index, SAMPLE].astype(np.int64), 0)  # (N, D) the neighbours' samples' steps + 1
    best = cand.max(axis=1, initial=0)
    take = best > sample  # a neighbour's sample is newer than the arm's own
    row = index[np.arange(n), np.argmax(cand, axis=1)]
    theirs = heard[row, 3:SAMPLE].reshape(n, 3 + HIGH, 3)
    tau = np.where(take, (ages[row] + 1) * dt, dt)
    out = taylor(np.where(take[:, None, None], theirs, own), tau)
    new_sample = np.where(take, best, sample)
    stale = (new_sample == 0) | (t + 1 - new_sample > horizon)
    out[stale, :3] = fallback[stale]
    out[stale, 3:] = 0.0
    new_sample[stale] = 0
    out[~active] = 0.0
    out[~active, :3] = initial_estimate(delta[~active])
    new_sample[~active] = 0
    out[informed] = measurement
    new_sample[informed] = t + 1
    return out[:, :3].copy(), out[:, 3:].copy(), new_sample
