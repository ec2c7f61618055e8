"""The task's per-arm numbers of one step: δ_i and the tracking error, and the reward
(``docs/environment.md``), compiled when numba is there (a few 7-joint arms make every numpy call
cost more than its arithmetic). :class:`Reward` is the reward in one place: a scenario's
:class:`~coop_marl.specs.RewardSpec` to the kernel's weights, the price of messages and the
team mean; :func:`action_penalty` is the training reward's price on acting."""

from __future__ import annotations

import numpy as np

from ..sim.kernels import compiled
from ..specs import RewardSpec

__all__ = ["Reward", "action_penalty", "step_rewards", "tracking"]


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


class Reward:
    """Every arm's reward of a step under ``spec`` (``docs/environment.md``): the kernel
    :func:`step_rewards` with the spec's weights, less ``message_cost`` per message the arm sent,
    and with ``mode="team"`` the mean over the live arms for every arm."""

    def __init__(self, spec: RewardSpec):
        self.spec = spec
        #: (w_error, w_manipulability, w_effort, w_limit, w_intrusion, w_collision, ε) of :func:`step_rewards`
        self.weights = np.array([spec.w_error, spec.w_manipulability, spec.w_effort, spec.w_limit, spec.w_intrusion,
                                 spec.w_collision, spec.error_scale if spec.error_form == "log" else 0.0])
        self.weights.flags.writeable = False
        #: whether a step's reward depends on more than the arm's own numbers (a price on messages, the team mean)
        self.pooled = bool(spec.message_cost) or spec.mode == "team"

    def per_arm(self, error, mu, u, joint_violation, vel_violation, min_distance, d_safe: float, out: np.ndarray) -> None:
        """The kernel's part into ``out`` (N,): each arm's own numbers of the step."""
        step_rewards(error, mu, u, joint_violation, vel_violation, min_distance, d_safe, self.weights, out)

    def pool(self, r: np.ndarray, sent: np.ndarray, live: np.ndarray) -> None:
        """In place on the kernel's ``r`` (N,) of one system: each message ``sent`` (N,) priced,
        then with ``mode="team"`` every arm given the mean over the ``live`` arms (0 with none)."""
        cost = self.spec.message_cost
        if cost:
            r -= cost * sent
        if self.spec.mode == "team":
            r[:] = r[live].mean() if live.any() else 0.0

    def __call__(self, error, mu, u, joint_violation, vel_violation, min_distance, d_safe: float, sent, live) -> np.ndarray:
        """(N,) every arm's reward of one system's step (:meth:`per_arm`, then :meth:`pool`)."""
        r = np.empty(len(u))
        self.per_arm(error, mu, u, joint_violation, vel_violation, min_distance, d_safe, r)
        if self.pooled:
            self.pool(r, sent, live)
        return r


def action_penalty(weight: float, actions: np.ndarray) -> np.ndarray:
    """(K,) the training reward's price on acting, c·mean(a²) of each row of ``actions`` (K, m)."""
    return weight * np.mean(np.square(actions), axis=1)
