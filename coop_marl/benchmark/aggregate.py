"""Normalised scores and the aggregate statistics RL papers report (Agarwal et al., NeurIPS 2021),
computed with rliable.

**The score** of an episode on scenario s, from its mean tracking error e (the episode's
integrated absolute error over its length, ``mean_error_mm``):

    score = 100 · (ln ē_zero(s) − ln e) / (ln ē_zero(s) − ln ē_qp_observer(s))

with fixed anchors measured on the same board: ln ē is the mean over the board's episodes of the
anchor policy on s, ``zero`` (no motion: 0) and ``qp_observer`` (the reference: 100). A policy
that halves qp_observer's error on a scenario where zero is 1000× worse scores 110. The log makes
0.004 mm and 2 mm as far apart as 2 mm and 1 m, which the linear team return cannot.

**The aggregates** over a group of scenarios (tasks) × runs, per row: the interquartile mean
(IQM), the optimality gap (100 − the mean of min(score, 100)), the probability of improvement
over ``qp_observer`` (P(X > Y) per task, averaged over tasks) and the performance profile (the
share of runs × tasks scoring above τ), each with the 95% stratified-bootstrap interval of
rliable. A run is an evaluation seed; for a learned row named over N checkpoints the k-th seed
runs checkpoint k mod N, so with as many seeds as checkpoints the runs are its training seeds.
A group over one run has no interval: its bounds are NaN and the tables say so.

**Ties.** Two runs whose errors differ by at most the score's resolution, ``max(RESOLUTION_MM,
RESOLUTION_REL · the larger error)`` (1 µm or 1%), are tied: P(improvement) counts the pair as
half, as the Mann-Whitney statistic counts an exact tie. Below 1 µm no tracking error on this
board means anything physical for a 1.3 m arm, and 1% is less than the spread between evaluation
seeds of one policy on every bundled scenario; without it, two rows 6e-5 mm apart on a scenario
read as P(improvement) = 0.75 instead of 0.5.

**Groups** follow what a scenario is, not only its tags: a family's draws are grouped by family
and split (``"channel: test"``); a bundled scenario is ``challenge`` when it is tagged so or its
channel is not ideal at some moment (its ``[channel]``, a channel or delay event, message noise), else
``nominal``, per robot.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..policies import is_privileged
from .rollout import EpisodeResult

__all__ = ["HIGH", "LOW", "METRIC", "Aggregate", "aggregate", "anchors", "as_record", "episode_scores", "group_of", "groups", "improvement",
           "tied_improvement", "RESOLUTION_MM", "RESOLUTION_REL", "Scores", "Gap", "generalisation", "family_splits", "Versus", "versus_base",
           "log_error", "mean_score", "Headroom", "headroom", "SuccessRate", "success_rates", "wilson", "SOLVED", "plain"]

#: the per-episode measure the score normalises (lower is better)
METRIC = "mean_error_mm"
#: the anchor policies: score 0 and score 100
LOW, HIGH = "zero", "qp_observer"
#: bootstrap replications of the IQM's, optimality gap's and mean's intervals (rliable's default is
#: 50,000), and of the probability of improvement's and the profiles' (a Mann-Whitney U test per
#: task and replication: scipy's call costs about a millisecond)
REPS, SLOW_REPS = 2_000, 500
#: the score's resolution: errors closer than max(RESOLUTION_MM, RESOLUTION_REL · the larger) are tied
RESOLUTION_MM, RESOLUTION_REL = 1e-3, 0.01
#: the performance profile's thresholds τ
TAUS = np.linspace(-50.0, 150.0, 81)


def log_error(value_mm: float) -> float:
    """ln of an error [mm], floored at 1e-9 mm (an exact zero stays finite)."""
    return math.log(max(value_mm, 1e-9))


def anchors(results: Iterable[EpisodeResult]) -> dict[str, tuple[float, float]]:
    """Per scenario, (mean ln e of ``zero``, mean ln e of ``qp_observer``) over their episodes;
    a scenario lacking either (or where they tie) has no anchors."""
    logs: dict[tuple[str, str], list[float]] = {}
    for r in results:
        if r.failed is None and r.job.row in (LOW, HIGH) and METRIC in r.metrics:
            logs.setdefault((r.job.row, str(r.job.scenario)), []).append(log_error(r.metrics[METRIC]))
    out = {}
    for (row, sc), _ in logs.items():
        if row == LOW and (HIGH, sc) in logs:
            lo, hi = float(np.mean(logs[(LOW, sc)])), float(np.mean(logs[(HIGH, sc)]))
            if lo != hi:
                out[sc] = (lo, hi)
    return out


class Scores(dict):
    """(row, scenario, seed) → score, with the ``anchors`` they were normalised with (the errors
    they stand for, which the ties are judged on: :func:`tied_improvement`)."""

    anchors: dict[str, tuple[float, float]]

    def errors(self, tasks: list[str]) -> np.ndarray:
        """(2, T) the anchors (lo, hi) of ``tasks``: error = exp(lo − score·(lo − hi)/100) [mm]."""
        return np.array([self.anchors[t] for t in tasks]).T


def episode_scores(results: list[EpisodeResult]) -> Scores:
    """(row, scenario, seed) → the episode's score, for every episode that did not fail on a
    scenario with anchors (several episodes of one seed: their mean)."""
    fixed = anchors(results)
    sums: dict[tuple[str, str, int], list[float]] = {}
    for r in results:
        sc = str(r.job.scenario)
        if r.failed is None and sc in fixed and METRIC in r.metrics:
            lo, hi = fixed[sc]
            sums.setdefault((r.job.row, sc, r.job.seed), []).append(100.0 * (lo - log_error(r.metrics[METRIC])) / (lo - hi))
    out = Scores({k: float(np.mean(v)) for k, v in sums.items()})
    out.anchors = fixed
    return out


def tied_improvement(lo_hi: np.ndarray | None):
    """P(X > Y) over (runs × tasks) score matrices x, y, per task averaged, with pairs whose errors
    are within the resolution counted as ties (half); ``lo_hi``: the tasks' anchors (2, T), or
    None for scores without anchors (then only equal scores tie)."""

    def probability(x: np.ndarray, y: np.ndarray) -> float:
        if lo_hi is None:
            diff = x[:, None, :] - y[None, :, :]
            return float(np.mean((diff > 0) + 0.5 * (diff == 0)))
        lo, hi = lo_hi
        ex, ey = (np.exp(lo - m * (lo - hi) / 100.0) for m in (x, y))
        a, b = ex[:, None, :], ey[None, :, :]
        tie = np.abs(a - b) <= np.maximum(RESOLUTION_MM, RESOLUTION_REL * np.maximum(a, b))
        return float(np.mean(np.where(tie, 0.5, (a < b).astype(float))))

    return probability


def mean_score(scores: dict[tuple[str, str, int], float], row: str, scenario: str) -> float:
    """The mean score of ``row`` on ``scenario`` over its seeds (NaN when it has none)."""
    mine = [v for (r, sc, _), v in scores.items() if r == row and sc == scenario]
    return float(np.mean(mine)) if mine else math.nan


@dataclass(frozen=True)
class Aggregate:
    """One row's aggregates over a group of scenarios: point estimate and (low, high) of each."""

    row: str
    tasks: tuple[str, ...]
    runs: int
    iqm: tuple[float, float, float]
    optimality_gap: tuple[float, float, float]
    mean: tuple[float, float, float]
    improvement: tuple[float, float, float] | None  # P(row > qp_observer); None for qp_observer itself and privileged rows
    profile: tuple[np.ndarray, np.ndarray, np.ndarray]  # τ-wise share above τ, its low and high
    privileged: bool = False  # a privileged row (the ceiling): not ranked, no P(improvement)


def _matrix(scores: dict[tuple[str, str, int], float], row: str, tasks: list[str], seeds: list[int]) -> np.ndarray:
    return np.array([[scores[(row, sc, s)] for sc in tasks] for s in seeds])


def aggregate(scores: dict[tuple[str, str, int], float], rows: list[str], tasks: list[str], seed: int = 0) -> list[Aggregate]:
    """The aggregates of every row of ``rows`` over the scenarios ``tasks`` where it and
    ``qp_observer`` have a score for every seed they share; rows with none are left out. Each
    row's bootstrap is seeded (``seed``): the same scores give the same intervals, whatever else
    is on the board."""
    from rliable import library as rly
    from rliable import metrics

    state = np.random.get_state()  # rliable 1.2's stratified bootstrap draws from numpy's global RNG
    np.random.seed(seed)
    try:
        return _aggregate(rly, metrics, scores, rows, tasks, seed)
    finally:
        np.random.set_state(state)


def _aggregate(rly, metrics, scores, rows, tasks, seed) -> list[Aggregate]:
    out = []
    for row in rows:
        seeds_of = {sc: {s for (r, t, s) in scores if r == row and t == sc} for sc in tasks}
        ref_of = {sc: {s for (r, t, s) in scores if r == HIGH and t == sc} for sc in tasks}
        mine = [sc for sc in tasks if seeds_of[sc] and ref_of[sc]]
        if not mine:
            continue
        seeds = sorted(set.intersection(*(seeds_of[sc] for sc in mine)))
        ref_seeds = sorted(set.intersection(*(ref_of[sc] for sc in mine)))
        if not seeds or not ref_seeds:
            continue
        x, y = _matrix(scores, row, mine, seeds), _matrix(scores, HIGH, mine, ref_seeds)
        np.random.seed(seed)  # each row's intervals from the same stream, whichever rows come before it
        point, ci = rly.get_interval_estimates(
            {row: x}, lambda m: np.array([metrics.aggregate_iqm(m), metrics.aggregate_optimality_gap(m, 100.0),
                                          metrics.aggregate_mean(m)]), reps=REPS)
        p, c = point[row], ci[row]
        improvement = None
        if row != HIGH and not is_privileged(row):
            tie = tied_improvement(scores.errors(mine) if isinstance(scores, Scores) else None)
            pp, pc = rly.get_interval_estimates({row: (x, y)}, tie, reps=SLOW_REPS)
            lo, hi = np.ravel(pc[row])
            improvement = _bounded(float(pp[row]), float(lo), float(hi), len(seeds))
        prof, prof_ci = rly.create_performance_profile({row: x}, TAUS, reps=SLOW_REPS)
        n = len(seeds)
        out.append(Aggregate(row, tuple(mine), n, _bounded(float(p[0]), float(c[0, 0]), float(c[1, 0]), n),
                             _bounded(float(p[1]), float(c[0, 1]), float(c[1, 1]), n), _bounded(float(p[2]), float(c[0, 2]), float(c[1, 2]), n),
                             improvement, (prof[row], prof_ci[row][0], prof_ci[row][1]), is_privileged(row)))
    return out


def _bounded(point: float, lo: float, hi: float, runs: int) -> tuple[float, float, float]:
    """(point, low, high), the bounds NaN over one run: a bootstrap over one run has no spread to
    show, and [144.4, 144.4] would read as certainty."""
    return (point, lo, hi) if runs > 1 else (point, math.nan, math.nan)


def improvement(scores: dict[tuple[str, str, int], float], row: str, over: str, tasks: list[str] | None = None,
                seed: int = 0) -> tuple[float, float, float]:
    """P(``row`` > ``over``): the probability that a run of ``row`` scores above a run of ``over``
    on a scenario, averaged over ``tasks`` (default: every scenario where both have scores), with
    its 95% stratified-bootstrap interval (rliable; ``SLOW_REPS`` replications, seeded by
    ``seed``); (point, low, high). Each row's runs are its seeds that have a score on every task.
    0.5 is no difference; a claim that ``row`` is better needs the interval above 0.5. Pairs within
    the score's resolution are ties (module docstring)."""
    from rliable import library as rly

    have = {r: {sc for (x, sc, _) in scores if x == r} for r in (row, over)}
    tasks = sorted(have[row] & have[over]) if tasks is None else list(tasks)
    for r in (row, over):
        if not tasks or not set(tasks) <= have[r]:
            raise ValueError(f"improvement: {r!r} has no score on {sorted(set(tasks) - have[r]) or 'any scenario'} of "
                             f"{tasks}; expected scores of both rows on every task: name the rows as the board does")
    x, y = (_matrix(scores, r, tasks, sorted(set.intersection(*({s for (q, sc, s) in scores if q == r and sc == t} for t in tasks))))
            for r in (row, over))
    state = np.random.get_state()  # rliable 1.2's stratified bootstrap draws from numpy's global RNG
    np.random.seed(seed)
    try:
        tie = tied_improvement(scores.errors(tasks) if isinstance(scores, Scores) else None)
        point, ci = rly.get_interval_estimates({row: (x, y)}, tie, reps=SLOW_REPS)
    finally:
        np.random.set_state(state)
    lo, hi = np.ravel(ci[row])
    return float(point[row]), float(lo), float(hi)


@dataclass(frozen=True)
class Gap:
    """One row's generalisation gap on a family: the IQM of its score on a sample of the train
    split and on the test split, and their difference (train − test) with its 95%
    stratified-bootstrap interval (each task's runs resampled: rliable)."""

    row: str
    train: float
    test: float
    gap: tuple[float, float, float]
    runs: int


def generalisation(scores: dict[tuple[str, str, int], float], rows: list[str], train: list[str], test: list[str],
                   seed: int = 0) -> list[Gap]:
    """Each row's :class:`Gap` over the train-sample scenarios ``train`` and the test-split ones
    ``test``, on the seeds it has a score for on every one of them (rows with none are left
    out; one seed has no interval). A positive gap scores the train sample higher."""
    from rliable import library as rly
    from rliable import metrics

    out, k, tasks = [], len(train), [*train, *test]

    def gap_of(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x[:, :k]) - metrics.aggregate_iqm(x[:, k:])])

    state = np.random.get_state()
    try:
        for row in rows:
            have = [{s for (r, t, s) in scores if r == row and t == sc} for sc in tasks]
            seeds = sorted(set.intersection(*have)) if tasks and all(have) else []
            if not seeds:
                continue
            m = _matrix(scores, row, tasks, seeds)
            np.random.seed(seed)
            point, ci = rly.get_interval_estimates({row: m}, gap_of, reps=REPS)
            gap = _bounded(float(point[row][0]), float(ci[row][0, 0]), float(ci[row][1, 0]), len(seeds))
            out.append(Gap(row, float(metrics.aggregate_iqm(m[:, :k])), float(metrics.aggregate_iqm(m[:, k:])), gap, len(seeds)))
    finally:
        np.random.set_state(state)
    return out


@dataclass(frozen=True)
class Versus:
    """A learned row against the policy it starts from on a group's scenarios: P(row > base) with
    its interval, the 10th percentile of the per-episode score difference row − base (paired by
    scenario and evaluation seed: how much it loses where it loses most), and the share of its
    episodes scoring below ``zero`` (score < 0)."""

    row: str
    base: str
    improvement: tuple[float, float, float] | None
    p10: float | None
    below_zero: float
    episodes: int


def versus_base(scores: dict[tuple[str, str, int], float], row: str, base: str | None, tasks: list[str], seed: int = 0) -> Versus | None:
    """:class:`Versus` of ``row`` over ``tasks`` (None when the row has no score there); ``base``
    None (no base on the board, or none: from scratch) leaves the comparison out."""
    mine = {(t, s): v for (r, t, s), v in scores.items() if r == row and t in tasks}
    if not mine:
        return None
    below = float(np.mean([v < 0 for v in mine.values()]))
    theirs = {(t, s): v for (r, t, s), v in scores.items() if r == base and t in tasks} if base else {}
    paired = [mine[k] - theirs[k] for k in mine if k in theirs]
    both = sorted({t for t, _ in mine} & {t for t, _ in theirs})
    imp = improvement(scores, row, base, both, seed) if both else None
    return Versus(row, base or "–", imp, float(np.percentile(paired, 10)) if paired else None, below, len(mine))


def family_splits(groups_: dict[str, list[str]]) -> dict[str, tuple[list[str], list[str]]]:
    """The families whose train sample and test split are both on the board: family → (train, test)."""
    return {name[:-len(": test")]: (groups_[name[:-len(": test")] + ": train"], tasks) for name, tasks in groups_.items()
            if name.endswith(": test") and name[:-len(": test")] + ": train" in groups_}


def groups(scenarios: list[str]) -> dict[str, list[str]]:
    """The board's scenarios as the aggregates' groups (module docstring): a family's draws by
    family and split (``"channel: test"``, both robots), the bundled ones per robot as
    ``challenge`` or ``nominal`` (``"iiwa: nominal"``), in board order; empty groups left out."""
    from ..task.scenario import load_scenario

    out: dict[str, list[str]] = {}
    for sc in scenarios:
        s = load_scenario(sc)
        out.setdefault(group_of(s), []).append(sc)
    return out


def group_of(s) -> str:
    """The aggregate group of scenario ``s`` (:func:`groups`)."""
    if "family" in s.tags:
        family, split = s.name.rpartition(":")[0], next((t for t in ("test", "train") if t in s.tags), "none")
        return f"{family}: {split}"
    lossy = not s.channel.ideal or any(e.kind in ("channel", "delay", "noise") for e in s.events)
    return f"{s.robot}: {'challenge' if 'challenge' in s.tags or lossy else 'nominal'}"


def as_record(a: Aggregate) -> dict:
    """``a`` as JSON: the point estimates and intervals, the tasks and runs (the profile's
    thresholds and shares too)."""
    def plain(values):  # NaN bounds (one run) as null: JSON has no NaN
        return [None if isinstance(v, float) and math.isnan(v) else v for v in values]

    return {"policy": a.row, "privileged": a.privileged, "scenarios": list(a.tasks), "runs": a.runs, "iqm": plain(a.iqm), "optimality_gap": plain(a.optimality_gap),
            "mean": plain(a.mean), "probability_of_improvement": None if a.improvement is None else plain(a.improvement),
            "profile": {"tau": TAUS.tolist(), "share": a.profile[0].tolist(), "low": a.profile[1].tolist(), "high": a.profile[2].tolist()}}


@dataclass(frozen=True)
class Headroom:
    """What a group's privileged row reaches beyond the best row that is not privileged: the
    IQM of each and the difference (privileged − best) with its 95% stratified-bootstrap
    interval (each row's runs resampled within each scenario, independently: rliable)."""

    ceiling: str
    best: str
    ceiling_iqm: float
    best_iqm: float
    headroom: tuple[float, float, float]
    tasks: tuple[str, ...]
    runs: tuple[int, int]


def headroom(scores: dict[tuple[str, str, int], float], found: list[Aggregate], seed: int = 0) -> Headroom | None:
    """The :class:`Headroom` of one group from its aggregates ``found``: the privileged row of
    the highest IQM against the row of the highest IQM among the others, on the scenarios both
    cover, each on its seeds with a score on all of them. None without a row of each kind."""
    from rliable import library as rly
    from rliable import metrics

    ceilings, others = [a for a in found if a.privileged], [a for a in found if not a.privileged]
    if not ceilings or not others:
        return None
    top, best = max(ceilings, key=lambda a: a.iqm[0]), max(others, key=lambda a: a.iqm[0])
    tasks = [t for t in top.tasks if t in best.tasks]
    if not tasks:
        return None
    x, y = (_matrix(scores, r, tasks, sorted(set.intersection(*({s for (q, t, s) in scores if q == r and t == task} for task in tasks))))
            for r in (top.row, best.row))
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        point, ci = rly.get_interval_estimates({"headroom": (x, y)}, lambda a, b: np.array([metrics.aggregate_iqm(a) - metrics.aggregate_iqm(b)]),
                                               reps=REPS)
    finally:
        np.random.set_state(state)
    value = _bounded(float(point["headroom"][0]), float(ci["headroom"][0, 0]), float(ci["headroom"][1, 0]), min(len(x), len(y)))
    return Headroom(top.row, best.row, float(metrics.aggregate_iqm(x)), float(metrics.aggregate_iqm(y)), value, tuple(tasks),
                    (len(x), len(y)))


#: a group is solved by a row that succeeds on at least this share of its episodes there
SOLVED = 0.95


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float, float]:
    """(rate, low, high): the share ``successes`` / ``n`` and its Wilson score interval (95%),
    which stays within [0, 1] and does not collapse to a point at 0 or n successes."""
    if n == 0:
        return math.nan, math.nan, math.nan
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class SuccessRate:
    """One row's success over a group's episodes (every scenario × seed): the rate with its 95%
    Wilson interval, the episodes counted, and whether the row solves the group (a rate of at
    least :data:`SOLVED`)."""

    row: str
    rate: tuple[float, float, float]
    episodes: int
    solved: bool
    privileged: bool


def success_rates(results: list[EpisodeResult], rows: list[str], tasks: list[str]) -> list[SuccessRate]:
    """Each row's :class:`SuccessRate` over its episodes on ``tasks`` that did not fail (rows
    with none are left out), from the ``success`` record of every episode."""
    out = []
    for row in rows:
        values = [r.metrics["success"] for r in results if r.job.row == row and str(r.job.scenario) in tasks and r.failed is None
                  and not math.isnan(r.metrics.get("success", math.nan))]
        if not values:
            continue
        rate = wilson(int(sum(v > 0.5 for v in values)), len(values))
        out.append(SuccessRate(row, rate, len(values), rate[0] >= SOLVED, is_privileged(row)))
    return out


def plain(value):
    """``value`` (dicts, lists, tuples of numbers) with NaN as None: JSON has no NaN."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return None if isinstance(value, float) and math.isnan(value) else value
