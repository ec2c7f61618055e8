"""Eq. (2): minimise ½ θ̇ᵀθ̇ − c1 (∂μ/∂θ)ᵀ θ̇ (Yoshikawa μ), or the ``log`` variant ∂ ln det(J Jᵀ)/∂θ."""

from __future__ import annotations

from typing import Literal

import numpy as np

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


_EYES: dict[int, np.ndarray] = {}


def identity(m: int) -> np.ndarray:
    """A shared read-only m×m identity (W = I in eq. 7, and the projection's ½‖u − u_d‖²)."""
    if m not in _EYES:
        eye = np.eye(m)
        eye.setflags(write=False)
        _EYES[m] = eye
    return _EYES[m]
