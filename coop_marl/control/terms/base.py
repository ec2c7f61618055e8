"""The interface every QP term follows (see :mod:`coop_marl.control.terms`).

A term is a small record with a ``kind`` (which part of the QP it adds to) and a call that
builds its matrices from one :class:`~coop_marl.views.LocalView`. Registering is subclassing:
every concrete :class:`Term` subclass is in :data:`TERMS` under its ``name``, and
:func:`configured_terms` makes the list a controller stacks from the gains alone.

The matrix records are slotted rather than frozen: they are made several times per agent-step,
and frozen dataclasses cost more to build. Treat them as values.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

__all__ = ["TERMS", "Box", "Equality", "Inequality", "Objective", "Term", "Variant", "configured_terms", "memoised"]

Kind = Literal["objective", "equality", "inequality", "box"]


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


@dataclass(frozen=True)
class Variant:
    """Which form of the controller a policy asks for; terms read it in :meth:`Term.configure`.

    ``observer``: eq. (1) towards the arm's reference estimate (``qp_observer``);
    ``feedforward``: add ρ_i ṙ_d to eq. (1) for informed arms; ``predict``: with ``observer``,
    each neighbour's δ_j predicted over its message's age (``qp_aware``, ``docs/network.md``).
    """

    observer: bool = False
    feedforward: bool = False
    predict: bool = False


#: every registered term class by name, in registration order (the order terms are stacked in)
TERMS: dict[str, type[Term]] = {}


class Term:
    """One piece of an arm's QP in x = θ̇_i [rad/s].

    Subclasses set ``name`` and ``kind`` (``"objective"`` → :class:`Objective`, ``"equality"`` →
    :class:`Equality`, ``"inequality"`` → :class:`Inequality`, ``"box"`` → :class:`Box`), set
    ``safety = True`` when the safety projection of learned commands must stack it too, and
    implement :meth:`configure` (from the gains: the term, or None when those gains switch it
    off) and ``__call__(view)`` (its matrices for one local view).
    """

    name: ClassVar[str]
    kind: ClassVar[Kind]
    safety: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            if cls.kind not in ("objective", "equality", "inequality", "box"):
                raise TypeError(f"term {cls.name!r}: kind {cls.kind!r}; expected objective, equality, inequality or box")
            TERMS[cls.name] = cls

    @classmethod
    def configure(cls, gains, variant: Variant) -> Term | None:
        """This term for ``gains`` (a :class:`~coop_marl.specs.GainSpec`), or None if it is off."""
        raise NotImplementedError

    def __call__(self, view) -> Objective | Equality | Inequality | Box:
        raise NotImplementedError

    def __repr__(self) -> str:
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items())
        return f"{type(self).__name__}({fields})"


def configured_terms(gains, variant: Variant = Variant(), *, safety_only: bool = False) -> tuple[Term, ...]:
    """Every registered term that ``gains`` switch on, in registration order (``safety_only``:
    only those the safety projection stacks)."""
    out = []
    for cls in TERMS.values():
        if safety_only and not cls.safety:
            continue
        term = cls.configure(gains, variant)
        if term is not None:
            out.append(term)
    return tuple(out)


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
