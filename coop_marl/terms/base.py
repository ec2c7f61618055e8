"""The matrices every QP term returns (see :mod:`coop_marl.terms`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Objective:
    """½ xᵀ P x + qᵀ x."""

    P: np.ndarray
    q: np.ndarray


@dataclass(frozen=True, eq=False)
class Equality:
    """C x = d."""

    C: np.ndarray
    d: np.ndarray


@dataclass(frozen=True, eq=False)
class Inequality:
    """G x ≤ h (zero rows allowed)."""

    G: np.ndarray
    h: np.ndarray

    def __len__(self) -> int:
        return len(self.h)


@dataclass(frozen=True, eq=False)
class Box:
    """lower ≤ x ≤ upper, element-wise."""

    lower: np.ndarray
    upper: np.ndarray
