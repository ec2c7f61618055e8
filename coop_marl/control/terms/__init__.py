"""QP terms of the patent's controller (``docs/maths.md``), one module each, behind one interface.

Every term is a :class:`Term`: a record built from the gains (:meth:`Term.configure`) whose call
returns the matrices of its piece of the QP for one :class:`~coop_marl.views.LocalView`, in the
joint-velocity variable x = θ̇_i [rad/s]:

* ``"objective"`` → :class:`Objective` ``(P, q)``: ½ xᵀ P x + qᵀ x (objectives add up);
* ``"equality"`` → :class:`Equality` ``(C, d)``: C x = d (rows stack);
* ``"inequality"`` → :class:`Inequality` ``(G, h)``: G x ≤ h (rows stack);
* ``"box"`` → :class:`Box` ``(lower, upper)``: lower ≤ x ≤ upper (boxes intersect).

The controller (:mod:`coop_marl.control.controller`) stacks whatever :func:`configured_terms`
returns and solves; the safety projection of learned commands stacks the terms marked
``safety``. Every module of this package is imported here, so a new term is one file here (a
:class:`Term` subclass) plus the gains it reads in :class:`~coop_marl.specs.GainSpec`
(``docs/extending.md``).
"""

from __future__ import annotations

import importlib
import pkgutil

from .base import TERMS, Box, Equality, Inequality, Objective, Term, Variant, configured_terms
from .consensus import Consensus, ObserverConsensus, consensus_equality, observer_equality
from .joint_limits import JointBox, joint_box
from .manipulability import Manipulability, manipulability_objective
from .obstacles import Obstacles, obstacle_inequality

for _module in pkgutil.iter_modules(__path__):  # the term files this package was not written with
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = [
    "TERMS",
    "Box",
    "Consensus",
    "Equality",
    "Inequality",
    "JointBox",
    "Manipulability",
    "Objective",
    "ObserverConsensus",
    "Obstacles",
    "Term",
    "Variant",
    "configured_terms",
    "consensus_equality",
    "joint_box",
    "manipulability_objective",
    "observer_equality",
    "obstacle_inequality",
]
