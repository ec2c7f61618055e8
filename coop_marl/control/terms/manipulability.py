"""Eq. (2): minimise ½ θ̇ᵀθ̇ − c1 (∂μ/∂θ)ᵀ θ̇ (Yoshikawa μ), or the ``log`` variant ∂ ln det(J Jᵀ)/∂θ."""

from __future__ import annotations

from typing import Literal

from ..solver import identity
from .base import Objective


def manipulability_objective(view, c1: float, variant: Literal["yoshikawa", "log"] = "yoshikawa"):
    """``Objective(P = I, q = −c1 · g)`` with g = ∂μ/∂θ, or 2 ∂μ/∂θ / μ for ``"log"``."""
    m = len(view.q)
    grad = view.manipulability_gradient
    if variant == "log":
        grad = 2.0 * grad / max(view.manipulability, 1e-12)
    elif variant != "yoshikawa":
        raise ValueError(f"manipulability variant {variant!r}; expected 'yoshikawa' or 'log'")
    return Objective(identity(m), -c1 * grad)
