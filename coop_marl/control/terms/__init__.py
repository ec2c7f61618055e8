"""QP terms of the patent's controller (SPEC §2), one module each, behind one interface.

Every term is a function of one :class:`~coop_marl.views.LocalView` (and its gains) returning
the matrices of its piece of the QP in the joint-velocity variable x = θ̇_i [rad/s]:

* :class:`Objective` ``(P, q)``: ½ xᵀ P x + qᵀ x;
* :class:`Equality` ``(C, d)``: C x = d;
* :class:`Inequality` ``(G, h)``: G x ≤ h;
* :class:`Box` ``(lower, upper)``: lower ≤ x ≤ upper.

The controller (:mod:`coop_marl.controller`) only stacks and solves; the residual-RL safety
projection stacks the very same obstacle and box terms.
"""

from __future__ import annotations

from .base import Box, Equality, Inequality, Objective
from .consensus import consensus_equality, observer_equality
from .joint_limits import joint_box
from .manipulability import manipulability_objective
from .obstacles import obstacle_inequality

__all__ = [
    "Box",
    "Equality",
    "Inequality",
    "Objective",
    "consensus_equality",
    "joint_box",
    "manipulability_objective",
    "observer_equality",
    "obstacle_inequality",
]
