"""The leaderboard's reports: the Markdown tables, JSON/CSV records and plots of a set of
measured episodes (:class:`~coop_marl.benchmark.rollout.EpisodeResult`). Every column, title,
format and note comes from the metric records (:mod:`coop_marl.benchmark.metrics`)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..argtypes import NAME_BYTES, portable_name
from ..policies import is_privileged
from ..task.scenario import list_scenarios, load_scenario
from .metrics import METRICS, column_notes
from .rollout import EpisodeResult

__all__ = ["PRIVILEGED_MARK", "RANK_BY", "aggregate_section", "marked", "success_section", "anchors_note", "divergence_section", "format_score", "named_list", "missing_anchors", "plural", "ranked", "tied_ranks", "bar_layout", "rank_key", "interval", "mean_curves", "label_groups", "network_conditions", "pareto_front", "plot_stem", "policy_styles", "scenario_label",
           "summary_heights", "write_json_csv", "write_markdown", "write_plots"]

#: how the tables mark a privileged row (the ceiling of the scale: not ranked, no P(improvement))
PRIVILEGED_MARK = " (privileged)"
#: the note under a table that holds a privileged row
PRIVILEGED_NOTE = ("(privileged): the ceiling of the scale, the reference's QP given what no arm can know (the true reference at "
                   "every arm, an ideal channel, the true state; docs/leaderboard.md); not ranked and left out of "
                   "P(improvement)")


def marked(row: str) -> str:
    """A row's name as the tables print it: a privileged row marked :data:`PRIVILEGED_MARK`."""
    return row + PRIVILEGED_MARK if is_privileged(row) else row


#: what rows are ranked by unless the caller names a metric: the normalised score
#: (:mod:`coop_marl.benchmark.aggregate`), within a scenario the mean of ln(mean error)
RANK_BY = "score"


def interval(values: list[float]) -> tuple[float, float, float]:
    """Mean over episodes and its 95% percentile-bootstrap interval (scipy.stats.bootstrap, seeded).

    A percentile interval stays within the values' range, so a count or a distance never gets a
    negative bound; with one value, or equal values, the interval is the mean itself.
    """
    x = np.asarray([v for v in values if not math.isnan(v)], dtype=float)
    if len(x) == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if len(x) == 1 or np.all(x == x[0]) or not np.all(np.isfinite(x)):
        return mean, mean, mean
    from scipy import stats

    ci = stats.bootstrap((x,), np.mean, confidence_level=0.95, method="percentile", n_resamples=2000, rng=0).confidence_interval
    return mean, float(ci.low), float(ci.high)


def _fmt(metric: str, mean: float, lo: float, hi: float) -> str:
    if math.isnan(mean):
        return "–"
    if math.isinf(mean):
        return "∞" if mean > 0 else "-∞"
    f = METRICS[metric].fmt
    return f.format(mean) if lo == hi else f"{f.format(mean)} [{f.format(lo)}, {f.format(hi)}]"


def write_json_csv(results: list[EpisodeResult], meta: dict, out: Path, scores: dict | None = None,
                   diverged: dict | None = None) -> None:
    """``results.json`` (``meta`` and one record per episode and metric, the normalised
    ``score`` among them where the board has its anchors, and ``diverged`` (1 or 0) for a learned
    row's episode paired with its base's: ``diverged`` maps (row, scenario, seed) to whether it
    diverges, :mod:`coop_marl.benchmark.divergence`) and ``results.csv`` (the records)."""
    records = []
    scores, diverged = scores or {}, diverged or {}
    # the scenario as the tables name it; a file's path in ``source`` (empty for a bundled name)
    labels = {sc: (name, "" if name == str(sc) else str(sc)) for sc in {r.job.scenario for r in results}
              for name in [scenario_label(sc)]}
    for r in results:
        name, source = labels[r.job.scenario]
        base = {"policy": r.job.row, "scenario": name, "source": source, "seed": r.job.seed}
        if r.failed:
            records.append({**base, "metric": "failed", "value": None, "error": r.failed})
            continue
        for k, v in r.metrics.items():
            records.append({**base, "metric": k, "value": None if (math.isnan(v) or math.isinf(v)) else v})
        key = (r.job.row, str(r.job.scenario), r.job.seed)
        if key in scores and math.isfinite(scores[key]):
            records.append({**base, "metric": "score", "value": scores[key]})
        if key in diverged:
            records.append({**base, "metric": "diverged", "value": float(diverged[key])})
    (out / "results.json").write_text(json.dumps({"meta": meta, "records": records}, indent=1, ensure_ascii=False), encoding="utf-8")
    with (out / "results.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=["policy", "scenario", "source", "seed", "metric", "value", "error"])
        w.writeheader()
        for rec in records:
            w.writerow(rec)


def scenario_label(sc: str) -> str:
    """How a scenario is named in tables and plot files: its own ``name`` (a path's file name
    never reaches a heading or a plot's path)."""
    return sc if sc in list_scenarios() else load_scenario(sc).name


def plot_stem(name: str) -> str:
    """The start of a scenario's plot files in ``plots/`` (``<stem>.png``, ``<stem>_pareto.png``):
    its name as every system holds it (:func:`~coop_marl.argtypes.portable_name`; ``ring4`` as it
    is, ``channel:1000`` → ``channel-1000~<digest>``)."""
    return portable_name(name, NAME_BYTES - len("_pareto.png"))


def network_conditions(sc: str, max_cycles: int | None = None) -> str:
    """The scenario's network in words, for its header: graph, links, channel and the events
    that change what the links carry. ``max_cycles``: the board's cap on the episode; the events
    after it are named apart, as never firing."""
    from ..task.topology import build_graph

    s = load_scenario(sc)
    t = s.topology
    graph = build_graph(t.kind, s.num_arms, edges=t.edges, rows=t.rows, p=t.p, seed=t.seed, hub=t.hub)
    informed = ", ".join(f"arm_{i}" for i in s.informed)
    words = [f"{t.kind} graph of {s.num_arms} arms, {graph.num_links} links, informed {informed}",
             f"channel: {s.channel.describe()}"]
    changes, late = [], []
    for ev in s.events:
        if ev.kind in ("noise", "delay", "channel", "link_down", "link_up"):
            said = f"{ev.describe()} at {ev.time:g} s" if ev.time is not None else f"{ev.describe()} at step {ev.step}"
            (late if max_cycles is not None and ev.at_step(s.dt) > max_cycles else changes).append(said)
    if changes:
        words.append("then " + "; ".join(changes))
    if late:
        words.append(f"never within the {max_cycles}-step cap: " + "; ".join(late))
    return "Network: " + "; ".join(words) + "."


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both coordinates (lower is better on both),
    sorted by the first coordinate: the front a plot of error against load draws."""
    keep = []
    for k, (x, y) in enumerate(points):
        if any(not (math.isfinite(v)) for v in (x, y)):
            continue
        dominated = any((x2 <= x and y2 <= y) and (x2 < x or y2 < y) for j, (x2, y2) in enumerate(points) if j != k)
        if not dominated:
            keep.append(k)
    return sorted(keep, key=lambda k: points[k])


def plural(n: int, word: str) -> str:
    """``1 scenario``, ``2 scenarios``: a count with its noun."""
    return f"{n} {word}{'' if n == 1 else 's'}"


def named_list(names: list[str], most: int = 3) -> str:
    """``a, b and c``; past ``most`` names the first two and how many more (``a, b and 5 more``)."""
    if len(names) > most:
        return f"{', '.join(names[:2])} and {len(names) - 2} more"
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def _trained_cell(trained_on: tuple[str, ...], sc: str) -> str:
    """The "trained on" cell of a row on scenario ``sc``: "–" for a hand-written policy; the
    training scenarios by name ("this scenario", "this + ring4 and star6"; past three, the
    first two and how many more: the provenance table lists them all)."""
    if not trained_on:
        return "–"
    label = scenario_label(sc)
    others = [t for t in trained_on if t != label]
    if not others:
        return "this scenario"
    return f"this + {named_list(others)}" if label in trained_on else named_list(others)


def learned_base(row: str) -> str | None:
    """The hand-written policy a learned row acts on (for the transfer section's comparison)."""
    from ..learning.algorithms import ALGORITHMS

    algorithm = ALGORITHMS.get(row.split(":")[0])
    return algorithm.base if algorithm is not None and algorithm.mode == "residual" else None


SCORE_NOTE = ("score: 100·(ln ē_zero − ln e)/(ln ē_zero − ln ē_qp_observer) of the episode's mean error e, with the "
              "anchors' mean ln ē on this scenario (0 = zero, 100 = qp_observer; docs/leaderboard.md)")
#: why a scenario's scores are "–": the anchor rows the score is normalised by are not on the board
NO_ANCHORS = ("the normalised score and its aggregates need the anchor rows zero (score 0) and qp_observer (score 100) on "
              "every scenario they cover")


def anchors_note(missing: list[str], scenarios: int, policies: list[str] | None = None) -> str:
    """What a board without the score's anchors on the scenarios ``missing`` (of ``scenarios``)
    says in its tables, its page and its stdout: "" when every scenario has them."""
    if not missing:
        return ""
    add = [a for a in ("zero", "qp_observer") if a not in (policies or [])]
    fix = f"add {' and '.join(add)} to --policies" if add else "let the zero and qp_observer rows run there"
    where = "this board has them on no scenario" if len(missing) == scenarios else f"{named_list(missing)} lack them"
    return f"No normalised score where the anchors are missing: {NO_ANCHORS}; {where} ({fix})."


def tied_ranks(shown: list[str]) -> list[str]:
    """The rank labels of rows in ranked order whose ranking values read ``shown``: neighbours
    that read the same (value and interval as printed) are one tie and share a rank marked ``=``
    (``["1=", "1=", "3"]``); the next row's rank counts the rows above it."""
    labels = []
    for k, value in enumerate(shown):
        start = k
        while start and shown[start - 1] == value:
            start -= 1
        tie = start < k or (k + 1 < len(shown) and shown[k + 1] == value)
        labels.append(f"{start + 1}{'=' if tie else ''}")
    return labels


def ranked(items: list, key, shown, tiebreak) -> list[tuple[str, object]]:
    """``items`` ranked by ``key`` (higher first) with :func:`tied_ranks`' labels; rows that tie
    (their ``shown`` equal) stand in the order of ``tiebreak`` (the board's order of its rows),
    not by the digits below what is printed."""
    groups: list[list] = []
    for x in sorted(items, key=lambda x: -key(x)):
        if groups and shown(groups[-1][0]) == shown(x):
            groups[-1].append(x)
        else:
            groups.append([x])
    rows = [x for g in groups for x in sorted(g, key=tiebreak)]
    return list(zip(tied_ranks([shown(x) for x in rows]), rows))


def rank_key(results: list[EpisodeResult], rank_by: str) -> float:
    """The value a row is ranked by over its episodes ``results`` (higher ranks first): the
    metric's mean signed by its direction, or for ``"score"`` the mean of −ln(mean error)
    (the order of the normalised score on every scenario, anchored or not)."""
    from .aggregate import METRIC, log_error

    if rank_by == "score":
        values = [-log_error(r.metrics[METRIC]) for r in results]
        return float(np.mean(values)) if values else -math.inf
    m = METRICS[rank_by]
    score = interval([r.metrics[rank_by] for r in results])[0]
    return -math.inf if math.isnan(score) else (1.0 if m.higher_is_better else -1.0) * score


def write_markdown(results: list[EpisodeResult], scenarios: list[str], policies: list[str], out: Path,
                    trained: dict[str, dict[str, tuple[str, ...]]] | None = None,
                    skipped: dict[tuple[str, str], str] | None = None, rank_by: str = RANK_BY,
                    scores: dict | None = None, aggregates: dict | None = None, gaps: dict | None = None,
                    outside: dict | None = None, versus: dict | None = None, success: dict | None = None,
                    headroom: dict | None = None, diverging: tuple[dict, list] | None = None) -> None:
    trained, skipped, scores = trained or {}, skipped or {}, scores or {}
    if rank_by == "score":
        ranked_by = "the normalised score (mean error on a log scale, 0 = zero, 100 = qp_observer; higher is better)"
    else:
        ranked_by = f"{METRICS[rank_by].title} ({'higher' if METRICS[rank_by].higher_is_better else 'lower'} is better)"
    missing = missing_anchors(scores, scenarios)
    if rank_by == "score" and len(missing) == len(scenarios):
        ranked_by = "the mean tracking error on a log scale (lower is better; the order the normalised score gives)"
    seeds = sorted({r.job.seed for r in results})
    caps = sorted({r.job.max_cycles for r in results if r.job.max_cycles is not None})
    steps = f"episodes capped at {caps[0]} steps" if len(caps) == 1 else "each scenario's full episode length"
    note = anchors_note(missing, len(scenarios), policies)
    lines = ["# coop_marl leaderboard", "",
             f"Mean over n = {plural(len(seeds), 'episode')} per cell (seeds {', '.join(map(str, seeds))}; {steps}) with the 95% "
             f"percentile-bootstrap interval of the mean in brackets; ranked by {ranked_by}; rows that read the same share "
             "a rank, marked =.", ""]
    if note and any((aggregates or {}).values()):  # (a board with no aggregate says so in their section)
        lines += [note, ""]
    lines += aggregate_section(aggregates or {}, note)
    lines += success_section(success or {}, headroom or {})
    lines += generalisation_section(gaps or {})
    lines += versus_section(versus or {})
    lines += divergence_section(*(diverging or ({}, [])))
    lines += envelope_section(outside or {}, scenarios)
    sets: dict[tuple[str, tuple[str, ...]], None] = {}
    for sc in scenarios:
        lines += [f"## {scenario_label(sc)}", "", network_conditions(sc, caps[0] if len(caps) == 1 else None), "",
                  "| rank | policy | trained on | score | " + " | ".join(m.title for m in METRICS.values()) + " |",
                  "|---:|---|---|---:|" + "---:|" * len(METRICS)]
        rows = []
        for p in policies:
            if (p, sc) in skipped:
                continue
            on = trained.get(p, {}).get(sc, ())
            if on:
                sets[(p, on)] = None
            mine = [r for r in results if r.job.scenario == sc and r.job.row == p]
            bad = [r for r in mine if r.failed]
            if bad:
                rows.append((-math.inf, f"| – | {p} | {_trained_cell(on, sc)} | failed: {bad[0].failed[:120]} |" + " |" * len(METRICS)))
                continue
            mine_scores = [v for (row, t, _), v in scores.items() if row == p and t == str(sc)]
            score_cell = format_score(*interval(mine_scores)) if mine_scores else "–"
            cells = [_trained_cell(on, sc), score_cell] + [_fmt(m, *interval([r.metrics.get(m, math.nan) for r in mine])) for m in METRICS]
            rows.append((rank_key(mine, rank_by), cells, p))
        # the cell a row is ranked by, as printed: rows that read the same there are a tie
        shown_at = 1 if rank_by == "score" and scenario_label(sc) not in missing else \
            2 + list(METRICS).index("mean_error_mm" if rank_by == "score" else rank_by)
        for label, (_, cells, p) in ranked([r for r in rows if len(r) == 3 and not is_privileged(r[2])], lambda r: r[0],
                                           lambda r, at=shown_at: r[1][at], lambda r: policies.index(r[2])):
            lines.append(f"| {label} | {p} | " + " | ".join(cells) + " |")
        ceiling = [r for r in rows if len(r) == 3 and is_privileged(r[2])]
        lines += [f"| – | {marked(p)} | " + " | ".join(cells) + " |" for _, cells, p in ceiling]
        lines += [r[1] for r in rows if len(r) == 2]
        gone = [(p, why) for p in policies if (why := skipped.get((p, sc)))]
        if gone:
            lines += ["", "Not run here: " + "; ".join(f"{p} ({why}; train one with coop-marl train --algorithms {p.split(':')[0]})"
                                                     for p, why in gone) + "."]
        score_note = SCORE_NOTE if scenario_label(sc) not in missing else f"score: – here, {NO_ANCHORS}"
        lines += ["", f"{score_note}; {column_notes()}" + (f" {PRIVILEGED_NOTE}." if ceiling else ""), ""]
    if sets:
        lines += ["Learned policies' training sets: " + "; ".join(f"{p}: {', '.join(on)}" for p, on in sets) + ".", ""]
    lines += _transfer_section(results, scenarios, policies, trained)
    (out / "leaderboard.md").write_text("\n".join(lines), encoding="utf-8")


def format_score(mean: float, lo: float, hi: float, digits: int = 1) -> str:
    """``mean [lo, hi]``; ``mean (one run: no interval)`` when the bounds are NaN (a group over one run)."""
    if math.isnan(mean):
        return "–"
    if math.isnan(lo) or math.isnan(hi):
        return f"{mean:.{digits}f} (one run: no interval)"
    return f"{mean:.{digits}f}" if lo == hi else f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def missing_anchors(scores: dict | None, scenarios: list[str]) -> list[str]:
    """The scenarios (by :func:`scenario_label`) of a board without the score's anchors there."""
    anchored = set(getattr(scores, "anchors", None) or {}) | {t for (_, t, _) in (scores or {})}
    return [scenario_label(sc) for sc in scenarios if str(sc) not in anchored]


def aggregate_section(aggregates: dict, note: str = "") -> list[str]:
    """The board's aggregate statistics (:func:`coop_marl.benchmark.aggregate.aggregate`), one
    table per group of scenarios, rows ranked by IQM (rows whose IQM and interval read the same
    share a rank); on a board without them, the section says why (``note``)."""
    title = "## Aggregates over scenarios and seeds"
    if not any(aggregates.values()):
        return [title, "", f"None. {note}", ""] if note else []
    lines = [title, "",
             "Normalised scores (0 = zero, 100 = qp_observer, on each scenario's mean error in log scale) aggregated as "
             "in Agarwal et al. (NeurIPS 2021) with rliable: IQM, optimality gap (100 − mean of min(score, 100); lower is "
             "better), mean, and the probability of improvement over qp_observer (P(X > Y) per scenario, averaged), each "
             "with its 95% stratified-bootstrap interval. A run is an evaluation seed; a learned row over N training seeds "
             "runs seed k on checkpoint k mod N. Rows whose IQM and interval read the same share a rank, marked =.", ""]
    for name, rows in aggregates.items():
        if not rows:
            continue
        tasks = [scenario_label(t) if Path(t).is_file() else t for t in rows[0].tasks]  # a file by its name, as its section
        lines += [f"### {name} ({', '.join(tasks)}; {plural(rows[0].runs, 'run')})", "",
                  "| rank | policy | IQM | optimality gap | mean | P(improvement over qp_observer) | scenarios × runs |",
                  "|---:|---|---:|---:|---:|---:|---:|"]
        order = [a.row for a in rows]
        ranks = ranked([a for a in rows if not a.privileged], lambda a: a.iqm[0], lambda a: format_score(*a.iqm),
                       lambda a, order=order: order.index(a.row))
        for label, a in [*ranks, *(("–", a) for a in rows if a.privileged)]:
            imp = "–" if a.improvement is None else format_score(*a.improvement, digits=2)
            lines.append(f"| {label} | {marked(a.row)} | {format_score(*a.iqm)} | {format_score(*a.optimality_gap)} | "
                         f"{format_score(*a.mean)} | {imp} | {len(a.tasks)} × {a.runs} |")
        lines += ["", PRIVILEGED_NOTE + ".", ""] if any(a.privileged for a in rows) else [""]
    return lines


def success_section(success: dict, headroom: dict) -> list[str]:
    """Per group: each row's success rate over its episodes with its 95% Wilson interval, and
    which rows solve the group (a rate of at least 95%); then the headroom of every group with a
    privileged row (:func:`coop_marl.benchmark.aggregate.headroom`)."""
    from .aggregate import SOLVED

    lines = []
    for name, rates in success.items():
        if not rates:
            continue
        if not lines:
            lines = ["## Success", "",
                     "The share of a row's episodes (scenarios × seeds) that succeed (every arm in the system within the "
                     "scenario's success tolerance of its target over the episode's last success window, no limit broken, "
                     f"nothing closer than d_safe; docs/scenarios.md) with its 95% Wilson interval. A row succeeding on at least "
                     f"{SOLVED:.0%} of its episodes solves the group.", ""]
        solved = [marked(r.row) for r in rates if r.solved]
        lines += [f"### Success — {name}", "", "| policy | success [95% Wilson] | episodes | solves the group |", "|---|---:|---:|---|",
                  *(f"| {marked(r.row)} | {r.rate[0]:.0%} [{r.rate[1]:.0%}, {r.rate[2]:.0%}] | {r.episodes} | "
                    f"{'yes' if r.solved else 'no'} |" for r in rates), "",
                  f"{name}: solved by {named_list(solved, most=len(solved))}." if solved else f"{name}: solved by no row.", ""]
    found = {name: h for name, h in headroom.items() if h is not None}
    if found:
        lines += ["## Headroom", "",
                  "Per group, the privileged row's IQM − the best other row's IQM (of the normalised score), with its 95% "
                  "stratified-bootstrap interval (each row's runs resampled within each scenario): what a policy could still "
                  "gain there.", "",
                  "| group | privileged row | its IQM | best other row | its IQM | headroom [95% CI] | runs |",
                  "|---|---|---:|---|---:|---:|---:|"]
        for name, h in found.items():
            lines.append(f"| {name} | {h.ceiling} | {h.ceiling_iqm:.1f} | {h.best} | {h.best_iqm:.1f} | {format_score(*h.headroom)} | "
                         f"{h.runs[0]}, {h.runs[1]} |")
        lines.append("")
    return lines


def _grouped(title: str, intro: str, groups: dict, heading: str, head: str, cells) -> list[str]:
    """A section ``title`` (with ``intro``) of one table per non-empty group: ``### heading — name``,
    the Markdown header ``head`` (with its alignment row), a row ``cells(item)`` per item."""
    lines = []
    for name, items in groups.items():
        if not items:
            continue
        if not lines:
            lines = [f"## {title}", "", intro, ""]
        lines += [f"### {heading} — {name}", "", *head.split("\n"), *(f"| {' | '.join(cells(x))} |" for x in items), ""]
    return lines


def generalisation_section(gaps: dict) -> list[str]:
    """Per family with its train sample and test split on the board: each row's IQM on both and
    the gap (train − test) with its interval (:func:`coop_marl.benchmark.aggregate.generalisation`)."""
    return _grouped(
        "Generalisation: the train sample against the test split",
        "IQM of the normalised score on a sample of each family's train split (its first draws) and on its published test "
        "split, and the gap train − test with its 95% stratified-bootstrap interval: a gap above 0 is what a method loses "
        "on scenarios it was not trained or tuned on.",
        {f: sorted(rows, key=lambda g: -g.test) for f, rows in gaps.items()}, "Generalisation",
        "| policy | IQM, train sample | IQM, test split | gap (train − test) | runs |\n|---|---:|---:|---:|---:|",
        lambda g: [g.row, f"{g.train:.1f}", f"{g.test:.1f}", format_score(*g.gap), str(g.runs)])


def versus_section(versus: dict) -> list[str]:
    """Per family's test split: each learned row against its base (:func:`coop_marl.benchmark.aggregate.versus_base`)."""
    return _grouped(
        "Learned rows against their base on the test splits",
        "P(improvement over the row's base) with its 95% stratified-bootstrap interval; the 10th percentile of the "
        "per-episode score difference to the base (paired by scenario and seed: what it loses where it loses most); the "
        "share of its test episodes scoring below zero (worse than not moving).",
        versus, "Against the base",
        "| policy | base | P(improvement over base) | 10th percentile of score − base | below zero | episodes |\n"
        "|---|---|---:|---:|---:|---:|",
        lambda v: [v.row, v.base, "–" if v.improvement is None else format_score(*v.improvement, digits=2),
                   "–" if v.p10 is None else f"{v.p10:.1f}", f"{v.below_zero:.0%}", str(v.episodes)])


def divergence_section(per_group: dict, found: list) -> list[str]:
    """The divergence record (:mod:`coop_marl.benchmark.divergence`): per group, each learned row's
    episodes paired with its base's and how many diverge; then every diverging episode with its
    numbers. Nothing on a board without a learned row that has a base."""
    from .divergence import FLOOR_MM, GROWING, MULTIPLE, STEADY

    if not per_group:
        return []
    lines = ["## Divergence", "",
             "Each learned row's episode against its base's episode on the same scenario and seed. It diverges when its "
             f"error grows over the episode's last quarter where the base's does not (growth, the mean error over the "
             f"quarter's last tenth over the mean over its first tenth: above {GROWING:g} and a rise of more than "
             f"{FLOOR_MM:g} mm, against at most {STEADY:g} or a rise within {FLOOR_MM:g} mm for the base), or when its "
             f"final error is above {MULTIPLE:g}× the base's and more than {FLOOR_MM:g} mm above it (docs/leaderboard.md).", ""]
    for name, counts in per_group.items():
        lines += [f"### Divergence — {name}", "",
                  f"| policy | base | episodes checked | diverging | growing | ending above {MULTIPLE:g}× the base |",
                  "|---|---|---:|---:|---:|---:|"]
        lines += [f"| {c.row} | {c.base} | {c.note} | – | – | – |" if c.note else
                  f"| {c.row} | {c.base} | {c.checked} | {c.flagged} | {c.growing} | {c.above_base} |" for c in counts]
        lines.append("")
    flagged = [d for d in found if d.flagged]
    if not flagged:
        return lines + ["No episode diverges from its base's.", ""]

    def why(d) -> str:
        return " and ".join(w for w, on in (("growing", d.growing), (f"above {MULTIPLE:g}× the base", d.above_base)) if on)

    lines += ["### Diverging episodes", "",
              "| policy | base | scenario | seed | growth | base's growth | final error [mm] | base's final error [mm] | why |",
              "|---|---|---|---:|---:|---:|---:|---:|---|"]
    lines += [f"| {d.row} | {d.base} | {scenario_label(d.scenario)} | {d.seed} | {d.growth:.2f} | {d.base_growth:.2f} | "
              f"{d.final_error_mm:.3g} | {d.base_final_error_mm:.3g} | {why(d)} |" for d in flagged]
    return lines + [""]


def envelope_section(outside: dict, scenarios: list[str]) -> list[str]:
    """The learned rows that act outside their training envelope on some scenarios, once per row:
    on how many, and what lies outside (each gap with the scenarios it holds on)."""
    if not outside:
        return []
    lines = ["## Outside the training envelope", "",
             "Scenarios where a learned row's checkpoints act outside the conditions they were trained on (graph degree, "
             "arm count, physics, channel, faults, ...): its numbers there measure transfer (docs/learning.md).", "",
             "| policy | scenarios outside | of the board's | what lies outside (scenarios) |", "|---|---:|---:|---|"]
    for row, per in outside.items():
        counts: dict[str, int] = {}
        for gaps in per.values():
            for g in gaps:
                counts[g] = counts.get(g, 0) + 1
        said = "; ".join(f"{g} ({n})" for g, n in sorted(counts.items(), key=lambda kv: -kv[1]))
        lines.append(f"| {row} | {len(per)} | {len(scenarios)} | {said} |")
    lines.append("")
    return lines


def _transfer_section(results: list[EpisodeResult], scenarios: list[str], policies: list[str],
                      trained: dict[str, dict[str, tuple[str, ...]]]) -> list[str]:
    """Learned policies on the scenarios they were not trained on, beside the QP they act on."""

    def mean(row: str, sc: str, metric: str) -> str:
        mine = [r for r in results if r.job.scenario == sc and r.job.row == row and not r.failed]
        return _fmt(metric, *interval([r.metrics[metric] for r in mine])) if mine else "–"

    body = []
    for sc in scenarios:
        for p in policies:
            on = trained.get(p, {}).get(sc, ())
            if not on or scenario_label(sc) in on:
                continue
            base = learned_base(p)
            body.append(f"| {scenario_label(sc)} | {p} | {', '.join(on)} | {mean(p, sc, 'final_error_mm')} | "
                        f"{mean(base, sc, 'final_error_mm') if base in policies else '–'} | {base or '–'} | "
                        f"{mean(p, sc, 'team_return')} | {mean(p, sc, 'violations')} |")
    if not body:
        return []
    return ["## Transfer: learned policies on scenarios they were not trained on", "",
            "| scenario | policy | trained on | final error [mm] | its base's final error [mm] | base | team return | violations |",
            "|---|---|---|---:|---:|---|---:|---:|", *body, ""]


def mean_curves(results: list[EpisodeResult], scenario: str, row: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """A scenario plot's curves of one row: time [s], mean tracking error [m] (floored at 1e-9
    for the log axis) and mean μ over its episodes that did not fail, cut to the shortest
    episode; None when there is none."""
    mine = [r for r in results if r.job.scenario == scenario and r.job.row == row and not r.failed]
    if not mine:
        return None
    length = min(len(r.error_curve) for r in mine)
    t = np.arange(1, length + 1) * mine[0].dt
    err = np.mean([r.error_curve[:length] for r in mine], axis=0)
    mu = np.mean([r.mu_curve[:length] for r in mine], axis=0)
    return t, np.maximum(err, 1e-9), mu


def bar_layout(num_scenarios: int, num_policies: int) -> tuple[np.ndarray, float]:
    """The summary plot's bar centres (policies × scenarios) and width: each scenario's group of
    bars side by side, one per policy in order, filling 0.8 of the unit its scenario owns."""
    width = 0.8 / max(num_policies, 1)
    return np.arange(num_scenarios)[None, :] + width * np.arange(num_policies)[:, None], width


def summary_heights(results: list[EpisodeResult], scenarios: list[str], policies: list[str]) -> np.ndarray:
    """The summary plot's bars, (policies × scenarios): each row's mean final error [mm] over its
    episodes that did not fail, floored at 1e-6 mm (a zero error still shows on the log axis);
    NaN (no bar) where every episode failed or none ran."""
    out = np.full((len(policies), len(scenarios)), np.nan)
    for k, p in enumerate(policies):
        for j, sc in enumerate(scenarios):
            mine = [r.metrics["final_error_mm"] for r in results if r.job.scenario == sc and r.job.row == p and not r.failed]
            if mine:
                out[k, j] = max(float(np.mean(mine)), 1e-6)
    return out


#: the colours of the rows: matplotlib's tab20, its ten dark shades first, then the ten light ones
PALETTE = [k for k in range(0, 20, 2)] + [k for k in range(1, 20, 2)]
#: the markers of the rows, and their line styles (curves that coincide stay apart by them)
MARKERS = ["o", "s", "^", "D", "v", "P", "X", "*", "<", ">", "h", "p"]
LINESTYLES = ["-", "--", "-.", ":"]


def policy_styles(policies: list[str]) -> dict[str, dict]:
    """A colour, a marker and a line style per row of a board, by its place in ``policies``: the
    same in every plot of the board, and distinct for up to 20 rows (tab20's colours, each row
    its own; past 20, the colour comes round again with another marker)."""
    import matplotlib

    tab20 = matplotlib.colormaps["tab20"].colors
    return {p: {"color": tab20[PALETTE[k % 20]], "marker": MARKERS[k % len(MARKERS)],
                "linestyle": LINESTYLES[(k // 2) % len(LINESTYLES)]} for k, p in enumerate(policies)}


def _legend_beside(fig, ax, **kw) -> None:
    """The axes' legend outside them, on the right, never over a curve or a point."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles, labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)


def write_plots(results: list[EpisodeResult], scenarios: list[str], policies: list[str], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    styles = policy_styles(policies)
    for sc in scenarios:
        fig, (ax_e, ax_m) = plt.subplots(1, 2, figsize=(12, 4))
        for p in policies:
            style = {**styles[p], "markevery": 0.1, "markersize": 4}
            curves = mean_curves(results, sc, p)
            if curves is None:
                continue
            t, err, mu = curves
            ax_e.semilogy(t, err, label=p, **style)
            ax_m.plot(t, mu, label=p, **style)
        name = scenario_label(sc)
        ax_e.set(xlabel="time [s]", ylabel="mean tracking error [m]", title=f"{name}: tracking error")
        ax_m.set(xlabel="time [s]", ylabel="mean manipulability μ", title=f"{name}: manipulability")
        _legend_beside(fig, ax_m)
        fig.tight_layout()
        fig.savefig(plots / f"{plot_stem(name)}.png", dpi=90, bbox_inches="tight")  # inside --out, whatever path the scenario came from
        plt.close(fig)
        _pareto_plot(plt, results, sc, policies, plots / f"{plot_stem(name)}_pareto.png", styles)
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(scenarios)), 4))
    x, width = bar_layout(len(scenarios), len(policies))
    for p, heights, left in zip(policies, summary_heights(results, scenarios, policies), x):
        ax.bar(left, heights, width, label=p, color=styles[p]["color"])
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(scenarios)) + 0.4 - width / 2, [scenario_label(sc) for sc in scenarios], rotation=30, ha="right")
    ax.set(ylabel="final tracking error [mm]", title="final tracking error across scenarios")
    _legend_beside(fig, ax)  # beside the bars, never over one
    fig.tight_layout()
    fig.savefig(plots / "summary.png", dpi=90, bbox_inches="tight")
    plt.close(fig)


def label_groups(points: list[tuple[float, float]], near: float) -> list[list[int]]:
    """The points (in display units) that lie within ``near`` of one another, chained: each group
    gets one label, so labels of points that coincide or nearly do never print over each other."""
    groups: list[list[int]] = []
    for k, (x, y) in enumerate(points):
        close = [g for g in groups if any(math.hypot(x - points[j][0], y - points[j][1]) < near for j in g)]
        merged = [k] + [j for g in close for j in g]
        groups = [g for g in groups if g not in close] + [sorted(merged)]
    return sorted(groups)




def _pareto_plot(plt, results: list[EpisodeResult], sc: str, policies: list[str], path: Path, styles: dict | None = None) -> None:
    """Final error against messages per agent-step, one point per policy (its colour and marker)
    with its intervals on both axes, numbered as in the legend beside the axes (points that lie
    on one another share one label, ``1,4``); the Pareto front (no policy better on both) drawn
    through its points."""
    styles = styles or policy_styles(policies)
    points, labels, errors = [], [], []
    for p in policies:
        mine = [r for r in results if r.job.scenario == sc and r.job.row == p and not r.failed]
        if not mine:
            continue
        mx, lx, hx = interval([r.metrics["messages"] for r in mine])
        my, ly, hy = interval([r.metrics["final_error_mm"] for r in mine])
        points.append((mx, my))
        labels.append(p)
        errors.append(((mx - lx, hx - mx), (my - ly, hy - my)))
    if not points:
        return
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for k, ((x, y), p, (ex, ey)) in enumerate(zip(points, labels, errors), 1):
        ax.errorbar([x], [max(y, 1e-6)], xerr=[[ex[0]], [ex[1]]], yerr=[[min(ey[0], y * 0.999)], [ey[1]]], fmt=styles[p]["marker"],
                    color=styles[p]["color"], capsize=3, label=f"{k} {p}")
    front = pareto_front(points)
    if len(front) > 1:
        ax.step([points[k][0] for k in front], [max(points[k][1], 1e-6) for k in front], where="post", color="0.3",
                linestyle="--", linewidth=1, label="Pareto front")
    ax.set_yscale("log")
    name = scenario_label(sc)
    ax.set(xlabel="messages per agent-step", ylabel="final tracking error [mm]", title=f"{name}: error against communication load")
    ax.margins(0.08)
    fig.canvas.draw()  # the axes' limits and scale fixed: the points in pixels
    shown = [tuple(ax.transData.transform((x, max(y, 1e-6)))) for x, y in points]
    for group in label_groups(shown, near=24.0):  # (a label is about 20 px wide at 8 pt)
        x, y = points[group[0]]
        ax.annotate(",".join(str(k + 1) for k in group), (x, max(y, 1e-6)), textcoords="offset points", xytext=(6, 5),
                    fontsize=8, fontweight="bold", color="0.15")
    _legend_beside(fig, ax)
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)


def write_aggregate_plots(aggregates: dict, out: Path, styles: dict | None = None) -> list[Path]:
    """``plots/aggregates.png`` (IQM, optimality gap and probability of improvement with their
    intervals, one row of panels per group) and ``plots/profiles.png`` (the performance profiles
    with their bands); nothing when no group has an aggregate. Returns the files written."""
    groups = {name: rows for name, rows in aggregates.items() if rows}
    if not groups:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .aggregate import TAUS

    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    styles = styles or policy_styles(list(dict.fromkeys(a.row for rows in groups.values() for a in rows)))
    fig, axes = plt.subplots(len(groups), 3, figsize=(13, 0.45 * max(len(r) for r in groups.values()) * len(groups) + 1.6 * len(groups)),
                             squeeze=False)
    for ax_row, (name, rows) in zip(axes, groups.items()):
        rows = sorted(rows, key=lambda a: a.iqm[0])
        y = np.arange(len(rows))
        for ax, what, title in ((ax_row[0], "iqm", "IQM of the score"), (ax_row[1], "optimality_gap", "optimality gap"),
                                (ax_row[2], "improvement", "P(improvement over qp_observer)")):
            est = [getattr(a, what) or (math.nan, math.nan, math.nan) for a in rows]
            mid = np.array([e[0] for e in est])
            err = np.array([[e[0] - e[1] for e in est], [e[2] - e[0] for e in est]])
            for k, a in enumerate(rows):  # each row in its colour and marker, as in every plot of the board
                ax.errorbar(mid[k:k + 1], y[k:k + 1], xerr=np.nan_to_num(err[:, k:k + 1]), fmt=styles[a.row]["marker"],
                            color=styles[a.row]["color"], capsize=3)
            ax.set_yticks(y, [a.row for a in rows] if ax is ax_row[0] else [""] * len(rows))
            ax.set_title(f"{name}: {title}", fontsize=9)
            if what == "improvement":
                ax.axvline(0.5, color="0.6", linestyle="--", linewidth=1)
                ax.set_xlim(-0.02, 1.02)
            else:
                ax.axvline(100.0 if what == "iqm" else 0.0, color="0.6", linestyle="--", linewidth=1)
    fig.tight_layout()
    paths = [plots / "aggregates.png"]
    fig.savefig(paths[0], dpi=90, bbox_inches="tight")
    plt.close(fig)
    fig, axes = plt.subplots(1, len(groups), figsize=(5.5 * len(groups), 4), squeeze=False)
    for ax, (name, rows) in zip(axes[0], groups.items()):
        for a in rows:
            share, lo, hi = a.profile
            ax.plot(TAUS, share, label=a.row, color=styles[a.row]["color"], linestyle=styles[a.row]["linestyle"],
                    marker=styles[a.row]["marker"], markevery=8, markersize=4)
            ax.fill_between(TAUS, lo, hi, alpha=0.12, color=styles[a.row]["color"])
        ax.set(xlabel="score τ", ylabel="share of runs × scenarios with score > τ", title=f"{name}: performance profiles")
        ax.axvline(100.0, color="0.6", linestyle="--", linewidth=1)
        _legend_beside(fig, ax)
    fig.tight_layout()
    paths.append(plots / "profiles.png")
    fig.savefig(paths[1], dpi=90, bbox_inches="tight")
    plt.close(fig)
    return paths
