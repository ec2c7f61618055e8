"""Eq. (2): minimise ½ θ̇ᵀθ̇ − c1 (∂μ/∂θ)ᵀ θ̇ (Yoshikawa μ), or the ``log`` variant ∂ ln det(J Jᵀ)/∂θ."""

from __future__ import annotations

from typing import Literal

from ..solver import identity
from .base import Objective, Term, Variant


def manipulability_objective(view, c1: float, variant: Literal["yoshikawa", "log"] = "yoshikawa"):
    """``Objective(P = I, q = −c1 · g)`` with g = ∂μ/∂θ, or 2 ∂μ/∂θ / μ for ``"log"``."""
    m = len(view.q)
    grad = view.manipulability_gradient
    if variant == "log":
        grad = 2.0 * grad / max(view.manipulability, 1e-12)
    elif variant != "yoshikawa":
        raise ValueError(f"manipulability variant {variant!r}; expected 'yoshikawa' or 'log'")
    return Objective(identity(m), -c1 * grad)


class Manipulability(Term):
    """Eq. (2): the minimum-norm objective with the manipulability push (c1 = 0: none)."""

    name, kind = "manipulability", "objective"

    def __init__(self, c1: float, variant: Literal["yoshikawa", "log"] = "yoshikawa"):
        self.c1, self.variant = c1, variant

    @classmethod
    def configure(cls, gains, variant: Variant):
        return cls(gains.c1, gains.manipulability)

    def __call__(self, view) -> Objective:
        return manipulability_objective(view, self.c1, self.variant)
