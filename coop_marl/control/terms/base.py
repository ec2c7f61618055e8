"""The matrices every QP term returns (see :mod:`coop_marl.terms`).

Slotted records rather than frozen ones: they are made several times per agent-step, and
frozen dataclasses cost about 4× as much to build. Treat them as values.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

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


def memoised(view, key: tuple, build: Callable[..., Any], *args: Any) -> Any:
    """``build(view, *args)`` once per view and key: a view is one arm's state at one step, so a
    term built from it (the box, the obstacle rows) is the same for every caller of that step.
    Views without a ``memo`` (hand-made ones) are built every time."""
    memo = getattr(view, "memo", None)
    if memo is None:
        return build(view, *args)
    found = memo.get(key)
    if found is None:
        found = memo[key] = build(view, *args)
    return found
