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
    klo, khi, neg, vmax = _constants(view.joint_limits, view.velocity_limits, kappa1, epsilon)
    kq = kappa1 * view.q
    lo = np.minimum(np.maximum(klo - kq, neg), vmax)
    hi = np.minimum(np.maximum(khi - kq, neg), vmax)
    return Box(lo, hi)


_CONSTANTS: dict = {}


def _constants(limits, vmax, kappa1, epsilon):
    """κ1(θ⁻ + ε), κ1(θ⁺ − ε), −θ̇_max, θ̇_max, kept while the same limit arrays are in use."""
    key = (kappa1, epsilon)
    hit = _CONSTANTS.get(key)
    if hit is not None and hit[0] is limits[0] and hit[1] is limits[1] and hit[2] is vmax:
        return hit[3]
    lower, upper = limits
    value = (kappa1 * (lower + epsilon), kappa1 * (upper - epsilon), -vmax, vmax)
    if not (lower.flags.writeable or upper.flags.writeable or vmax.flags.writeable):
        _CONSTANTS[key] = (lower, upper, vmax, value)  # only arrays nobody can change in place
    return value
