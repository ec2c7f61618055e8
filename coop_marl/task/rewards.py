"""The task's per-arm numbers of one step: δ_i and the tracking error, and the reward
(``docs/environment.md``), compiled when numba is there (a few 7-joint arms make every numpy call
cost more than its arithmetic)."""

from __future__ import annotations

import numpy as np

from ..sim.kernels import compiled

__all__ = ["step_rewards", "tracking"]


@compiled
def tracking(ee, offsets, r_d, delta, error):
    """δ_i = p_i − o_i and the tracking error ‖δ_i − r_d‖ of every arm; ``r_d`` (1, 3), one
    reference for all, or (N, 3), each arm's own (the copies of a vector engine)."""
    per_arm = r_d.shape[0] > 1
    for i in range(ee.shape[0]):
        ri = i if per_arm else 0
        s = 0.0
        for a in range(3):
            d = ee[i, a] - offsets[i, a]
            delta[i, a] = d
            e = d - r_d[ri, a]
            s += e * e
        error[i] = np.sqrt(s)


@compiled
def step_rewards(error, mu, u, joint_violation, velocity_violation, min_distance, d_safe, weights, out):
    """r_i = −w_error ψ(e_i) + w_manipulability μ_i − w_effort ‖u_i‖² − w_limit (joint + velocity
    violation) − w_intrusion max((d_s − d_i)/d_s, 0) − w_collision [d_i ≤ 0] of every arm;
    ``weights``: (w_error, w_manipulability, w_effort, w_limit, w_intrusion, w_collision, ε) with
    ψ(e) = e when ε = 0 (the linear error term) and ψ(e) = ln(1 + e/ε) when ε > 0 (the log one)."""
    n, m = u.shape
    scale = max(d_safe, 1e-9)
    for i in range(n):
        effort = 0.0
        for k in range(m):
            effort += u[i, k] * u[i, k]
        intrusion = max((d_safe - min_distance[i]) / scale, 0.0)
        limit = (1.0 if joint_violation[i] else 0.0) + (1.0 if velocity_violation[i] else 0.0)
        collision = 1.0 if min_distance[i] <= 0.0 else 0.0
        err = error[i] if weights[6] <= 0.0 else np.log1p(error[i] / weights[6])
        out[i] = (-weights[0] * err + weights[1] * mu[i] - weights[2] * effort - weights[3] * limit
                  - weights[4] * intrusion - weights[5] * collision)
