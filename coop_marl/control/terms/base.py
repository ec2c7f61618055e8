"""The matrices every QP term returns (see :mod:`coop_marl.terms`).

Slotted records rather than frozen ones: they are made several times per agent-step, and
frozen dataclasses cost about 4× as much to build. Treat them as values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True, eq=False)
class Objective:
    """½ xᵀ P x + qᵀ x."""

    P: np.ndarray
    q: np.ndarray


@dataclass(slots=True, eq=False)
class Equality:
    """C x = d."""

    C: np.ndarray
    d: np.ndarray


@dataclass(slots=True, eq=False)
class Inequality:
    """G x ≤ h (zero rows allowed)."""

    G: np.ndarray
    h: np.ndarray

    def __len__(self) -> int:
        return len(self.h)


@dataclass(slots=True, eq=False)
class Box:
    """lower ≤ x ≤ upper, element-wise."""

    lower: np.ndarray
    upper: np.ndarray
