"""Eqs. (4)–(5) merged into one box (paragraph [0080]):

    ξ⁻_p = max(κ1 (θ⁻_p + ε − θ_p), θ̇⁻_p),   ξ⁺_p = min(κ1 (θ⁺_p − ε − θ_p), θ̇⁺_p)
"""

from __future__ import annotations

import numpy as np

from .base import Box


def joint_box(view, kappa1: float, epsilon: float):
    """``Box(ξ⁻, ξ⁺)`` [rad/s] from the joint angles, angle limits and velocity limits.

    Both bounds are also kept inside the velocity limits [−θ̇_max, θ̇_max], so that a joint
    pushed outside its ε margin returns at most at full speed; the clip is monotone, so
    ξ⁻ ≤ ξ⁺ whenever the angle range exceeds 2ε (checked when the scenario loads).
    """
    lower, upper = view.joint_limits
    vmax = view.velocity_limits
    neg = -vmax
    lo = np.minimum(np.maximum(kappa1 * (lower + epsilon - view.q), neg), vmax)
    hi = np.minimum(np.maximum(kappa1 * (upper - epsilon - view.q), neg), vmax)
    return Box(lo, hi)
