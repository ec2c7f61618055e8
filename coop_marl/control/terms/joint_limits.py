"""Eqs. (4)–(5) merged into one box (paragraph [0080]):

    ξ⁻_p = max(κ1 (θ⁻_p + ε − θ_p), θ̇⁻_p),   ξ⁺_p = min(κ1 (θ⁺_p − ε − θ_p), θ̇⁺_p)
"""

from __future__ import annotations

import numpy as np

from ...sim.kernels import numba
from .base import Box, Term, Variant, memoised


def joint_box(view, kappa1: float, epsilon: float):
    """``Box(ξ⁻, ξ⁺)`` [rad/s] from the joint angles, angle limits and velocity limits.

    Both bounds are also kept inside the velocity limits [−θ̇_max, θ̇_max], so that a joint
    pushed outside its ε margin returns at most at full speed; the clip is monotone, so
    ξ⁻ ≤ ξ⁺ whenever the angle range exceeds 2ε (checked when the scenario loads).
    """
    return memoised(view, ("joint_box", kappa1, epsilon), _build_box, kappa1, epsilon)


def _build_box(view, kappa1: float, epsilon: float) -> Box:
    lower, upper = view.joint_limits
    bounds = box_bounds(view.q, lower, upper, view.velocity_limits, kappa1, epsilon)
    bounds.flags.writeable = False  # shared by the QP and the projection of the step
    return Box(bounds[0], bounds[1])


def box_bounds(q, lower, upper, vmax, kappa1, epsilon):
    """(2, m): ξ⁻ and ξ⁺ of :func:`joint_box`, one joint at a time (compiled when numba is there:
    a dozen numpy calls on 7-vectors cost three times the loop)."""
    m = q.shape[0]
    out = np.empty((2, m))
    for p in range(m):
        v = vmax[p]
        out[0, p] = min(max(kappa1 * (lower[p] + epsilon - q[p]), -v), v)
        out[1, p] = min(max(kappa1 * (upper[p] - epsilon - q[p]), -v), v)
    return out


if numba is not None:
    box_bounds = numba.njit(cache=True, nogil=True)(box_bounds)


class JointBox(Term):
    """The merged joint box of eqs. (4)–(5); the safety projection stacks it too."""

    name, kind, safety = "joint_box", "box", True

    def __init__(self, kappa1: float, epsilon: float):
        self.kappa1, self.epsilon = kappa1, epsilon

    @classmethod
    def configure(cls, gains, variant: Variant):
        return cls(gains.kappa1, gains.epsilon)

    def __call__(self, view) -> Box:
        return joint_box(view, self.kappa1, self.epsilon)
