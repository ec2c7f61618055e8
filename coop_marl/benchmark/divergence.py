"""The divergence record: a learned row's episode against its base's episode on the same scenario
and seed, flagged when the learned error grows where the base's does not, or when it ends far
above the base's (no learned row may fail silently, averaged away in an IQM).

**Growth** of one episode's error curve e(k) (the live arms' mean error at each step): over the
curve's last :data:`WINDOW` (a quarter of its steps), the mean of e over the window's last
:data:`SLICE` (a tenth of it) divided by the mean over its first tenth. On a 1,000-step episode
that is steps 751–775 against 976–1000. A curve *grows* when that ratio is above
:data:`GROWING` (1.5) and the rise (late mean − early mean) is above :data:`FLOOR_MM`; it is
*steady* when the ratio is at most :data:`STEADY` (1.1) or the rise is at most the floor.

**An episode diverges** when either holds, against the base's episode of the same scenario and
seed:

* *growing*: the learned curve grows and the base's is steady;
* *above the base*: the learned final error is above :data:`MULTIPLE` (2) × the base's and more
  than :data:`FLOOR_MM` above it.

Why these numbers: on full-length episodes of the families' first test draws, the bases' growth
at their end was 0.4–1.13 where they converge (1.13 a rise of 0.04 mm), and 1.7 on a channel draw whose target keeps moving
(there the learned rows grow as much, and are not flagged). 1.1 leaves a converged base room to
wobble (with the floor); 1.5 is a rise no converging controller shows at its end. 2× is the bar the learned rows
are held to (none ending above twice its base's final error). 0.1 mm is the repeatability of the
bundled arms (the iiwa's and the Panda's datasheets: ±0.1 mm): differences below it are no
tracking failure an arm could show, so a base converged to micrometres against a learned row at
0.05 mm does not flag.

A row is checked where its base's row is on the board; elsewhere the board says "base not on
the board". Rows trained from scratch have no base and are not checked.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .rollout import EpisodeResult

__all__ = ["BASE_MISSING", "FLOOR_MM", "GROWING", "MULTIPLE", "NO_BASE", "SLICE", "STEADY", "WINDOW", "Divergence", "RowDivergence", "base_of",
           "divergence", "divergences", "growth", "rise_mm", "row_counts", "thresholds"]

#: the share of the curve's last steps the growth looks at, and the share of that window at each end
WINDOW, SLICE = 0.25, 0.10
#: the learned curve grows above this ratio; the base's is steady at or below this one
GROWING, STEADY = 1.5, 1.1
#: the learned final error flags above this multiple of the base's
MULTIPLE = 2.0
#: differences of error below this [mm] never flag (the arms' repeatability)
FLOOR_MM = 0.1


def thresholds() -> dict[str, float]:
    """The rule's constants, as ``results.json`` records them."""
    return {"window": WINDOW, "slice": SLICE, "growing": GROWING, "steady": STEADY, "multiple": MULTIPLE, "floor_mm": FLOOR_MM}


def _ends(curve: Iterable[float]) -> tuple[float, float] | None:
    """(mean of the window's first slice, mean of its last slice) [mm] of an error curve [m];
    None for a curve of fewer than 2 steps."""
    e = 1e3 * np.asarray(list(curve), dtype=float)
    if len(e) < 2:
        return None
    window = e[-max(2, math.ceil(WINDOW * len(e))):]
    k = max(1, round(SLICE * len(window)))
    return float(window[:k].mean()), float(window[-k:].mean())


def growth(curve: Iterable[float]) -> float:
    """The growth ratio of an error curve [m] (module docstring): the mean error over the last tenth
    of its last quarter over the mean over that quarter's first tenth; 1 for an exact zero to zero,
    ∞ from zero to more, NaN for a curve of fewer than 2 steps."""
    ends = _ends(curve)
    if ends is None:
        return math.nan
    early, late = ends
    if early == 0:
        return 1.0 if late == 0 else math.inf
    return late / early


def rise_mm(curve: Iterable[float]) -> float:
    """How much the error rose over the growth's window [mm]: its last slice's mean − its first's."""
    ends = _ends(curve)
    return math.nan if ends is None else ends[1] - ends[0]


def _final_mm(r: EpisodeResult) -> float:
    value = r.metrics.get("final_error_mm")
    return float(value) if value is not None else (1e3 * r.error_curve[-1] if r.error_curve else math.nan)


@dataclass(frozen=True)
class Divergence:
    """One learned episode against its base's (same scenario and seed): both growth ratios, both
    final errors [mm], and which of the two conditions flag it."""

    row: str
    base: str
    scenario: str
    seed: int
    growth: float
    base_growth: float
    final_error_mm: float
    base_final_error_mm: float
    growing: bool
    above_base: bool

    @property
    def flagged(self) -> bool:
        return self.growing or self.above_base


def divergence(learned: EpisodeResult, base: EpisodeResult) -> Divergence:
    """The :class:`Divergence` of ``learned`` against ``base``, its base's episode on the same
    scenario and seed."""
    g, gb = growth(learned.error_curve), growth(base.error_curve)
    grows = g > GROWING and rise_mm(learned.error_curve) > FLOOR_MM
    steady = not (gb > STEADY) or not (rise_mm(base.error_curve) > FLOOR_MM)
    final, base_final = _final_mm(learned), _final_mm(base)
    above = final > MULTIPLE * base_final and final - base_final > FLOOR_MM
    return Divergence(learned.job.row, base.job.row, str(learned.job.scenario), learned.job.seed, g, gb, final, base_final,
                      bool(grows and steady), bool(above))


def divergences(results: list[EpisodeResult], bases: dict[str, str | None]) -> list[Divergence]:
    """Every episode of a row of ``bases`` (row → its base's row on the board, None: none there)
    paired with its base's episode of the same scenario and seed; episodes that failed, or whose
    base's episode is not on the board or failed, are not paired."""
    by_key = {(r.job.row, str(r.job.scenario), r.job.seed): r for r in results if r.failed is None}
    out = []
    for r in results:
        base = bases.get(r.job.row)
        if base is None or r.failed is not None:
            continue
        other = by_key.get((base, str(r.job.scenario), r.job.seed))
        if other is not None:
            out.append(divergence(r, other))
    return out


@dataclass(frozen=True)
class RowDivergence:
    """One row's count over a group's episodes: paired with its base's (``checked``), flagged and
    why; ``note`` says why nothing was checked (no base on the board)."""

    row: str
    base: str
    checked: int
    flagged: int
    growing: int
    above_base: int
    note: str = ""


#: why a row's episodes are not checked
NO_BASE, BASE_MISSING = "no base: trained from scratch", "base not on the board"


def row_counts(found: list[Divergence], bases: dict[str, str | None], base_names: dict[str, str | None], tasks: list[str],
               present: set[tuple[str, str]]) -> list[RowDivergence]:
    """Per learned row of ``bases`` (row → its base's row on the board, or None) with an episode on
    ``tasks`` (``present``: the board's (row, scenario) pairs), its :class:`RowDivergence` there. A
    row without a base (``base_names``: row → its base's name, None from scratch) is listed with
    the note :data:`NO_BASE`, one whose base is not on the board with :data:`BASE_MISSING`."""
    out = []
    for row, base in bases.items():
        if not any((row, t) in present for t in tasks):
            continue
        if base is None:
            named = base_names.get(row)
            out.append(RowDivergence(row, named or "–", 0, 0, 0, 0, BASE_MISSING if named else NO_BASE))
            continue
        mine = [d for d in found if d.row == row and d.scenario in tasks]
        out.append(RowDivergence(row, base, len(mine), sum(d.flagged for d in mine), sum(d.growing for d in mine),
                                 sum(d.above_base for d in mine)))
    return out


def base_of(name: str) -> str | None:
    """The hand-written policy a learned policy acts on (a residual's or a gate's), or None (from
    scratch, or not learned)."""
    from ..learning.algorithms import ALGORITHMS

    algorithm = ALGORITHMS.get(name)
    return algorithm.base if algorithm is not None and algorithm.mode in ("residual", "gate") else None
