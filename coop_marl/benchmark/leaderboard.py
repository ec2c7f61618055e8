"""Scripted benchmark leaderboard: policies × scenarios × seeds → tables, JSON/CSV and plots.

    coop-marl leaderboard --quick                 # the quick suite, about a minute
    coop-marl leaderboard                         # every scenario tagged "benchmark"
    coop-marl leaderboard --policies qp zero residual_ppo=runs/rppo/model.zip --seeds 0 1 2
    coop-marl leaderboard --runs results/training  # a campaign's runs: a row per algorithm over its seeds

Every number except the controller time (wall clock) is a deterministic function of the
command line: the same command gives the same table.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib.util
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from ..argtypes import output_folder
from ..env import parallel_env
from ..errors import nearest
from ..task.family import list_families
from ..task.scenario import list_scenarios, load_scenario, parse_name, split_names
from ..version import __version__
from . import aggregate, divergence, html, report
from .distributed import run_on_ray
from .metrics import METRICS
from .report import RANK_BY
from .rollout import EpisodeResult, Job, run_episode

__all__ = ["DEFAULT_POLICIES", "HAND_WRITTEN", "campaign_rows", "default_policies", "main", "run_leaderboard"]



def default_policies() -> tuple[str, ...]:
    """The board without ``--policies``: the QP family, every registered algorithm that the model
    zoo holds a checkpoint of (for any robot; scenarios of a robot it lacks skip that row, and the
    board says so), the trivial policies, and the privileged row ``qp_privileged``: the ceiling of
    the scale, marked, left out of the ranks and of P(improvement), read as each group's headroom."""
    from ..learning import zoo
    from ..learning.algorithms import ALGORITHMS

    bundled = {a for a, _ in zoo.available()}
    return ("qp", "qp_observer", "qp_aware", "qp_event", "qp_minnorm", "qp_central", *(a for a in ALGORITHMS if a in bundled), "zero",
            "random", "qp_privileged")


DEFAULT_POLICIES = default_policies()
#: the default board's rows that are not learned (beside a campaign's rows with ``--runs``)
HAND_WRITTEN = ("qp", "qp_observer", "qp_aware", "qp_event", "qp_minnorm", "qp_central", "zero", "random", "qp_privileged")


def campaign_runs(folder: str | Path) -> tuple[dict[str, dict[str, list[Path]]], list[Path]]:
    """A training campaign's folder (``coop-marl train --out``) → its complete runs as
    {algorithm: {training label: runs by seed}}, and the unfinished runs (a later ``train``
    resumes them). A folder without a run is a CoopMarlError."""
    from ..errors import CoopMarlError

    if not Path(folder).is_dir():
        raise CoopMarlError(f"--runs {str(folder)!r}: no such folder; give the folder that coop-marl train --out wrote "
                            "(its runs are folders with a config.json)")
    found: dict[str, dict[str, list[tuple[int, Path]]]] = {}
    unfinished = []
    for cfg_file in sorted(Path(folder).glob("*/config.json")):
        cfg = json.loads(cfg_file.read_text(encoding="utf-8"))
        if cfg["agent_steps"] < cfg["hyperparams"]["total_steps"]:
            unfinished.append(cfg_file.parent)
            continue
        found.setdefault(cfg["algorithm"], {}).setdefault(cfg["scenario"], []).append((cfg["seed"], cfg_file.parent))
    if not found:
        raise CoopMarlError(f"--runs {str(folder)!r}: no complete training run in it (a run is a folder with its config.json, "
                            f"as coop-marl train --out writes){f'; {len(unfinished)} are unfinished' if unfinished else ''}")
    return {a: {label: [p for _, p in sorted(runs)] for label, runs in per.items()} for a, per in found.items()}, unfinished


def campaign_rows(folder: str | Path, complete: dict | None = None) -> tuple[list[str], int]:
    """One learned row per algorithm of a campaign, ``algorithm=RUN,RUN,...`` over its complete
    runs of every robot (a scenario evaluates the runs of its own robot), and the most runs one
    robot has in a row (the evaluation seeds that run each once). An algorithm trained on two
    training sets of one robot is a CoopMarlError: one row must be one training set per robot.
    ``complete``: the folder's complete runs as :func:`campaign_runs` gave them (else it is read)."""
    from ..errors import CoopMarlError
    from ..learning.checkpoint import robot_of

    rows, most = [], 0
    for algorithm, per_label in (complete if complete is not None else campaign_runs(folder)[0]).items():
        by_robot: dict[str | None, list[str]] = {}
        for runs in per_label.values():
            robot = robot_of(runs[0])
            if robot in by_robot:
                raise CoopMarlError(f"--runs {str(folder)!r}: {algorithm} has runs of several training sets for the {robot} "
                                    f"({', '.join(sorted(l for l, r in per_label.items() if robot_of(r[0]) == robot))}); "
                                    "one row is one training set per robot: give each set its own --out folder")
            by_robot[robot] = [str(p) for p in runs]
            most = max(most, len(runs))
        rows.append(f"{algorithm}={','.join(p for runs in by_robot.values() for p in runs)}")
    return rows, most
QUICK_MAX_CYCLES = 300

def _git_revision() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _scenario_hash(name: str) -> str:
    source = load_scenario(name).source
    return hashlib.sha256(Path(source).read_bytes()).hexdigest()[:16] if source else ""


def episode_jobs(specs: list[tuple[str, str | None]], rows: list[str], scenarios: list[str], seeds: list[int],
                 episodes: int, max_cycles: int | None = None, trust: bool = False,
                 skipped: dict[tuple[str, str], str] | None = None) -> list[Job]:
    """Every (scenario, row, seed, episode) job but the (row, scenario) cells in ``skipped``.
    Episode e of seed s runs with seed s + 100000·e; ``name=A,B,C`` (several training seeds in one
    row) runs the k-th evaluation seed on checkpoint k mod n of the n that are of the scenario's
    robot (a row may hold the runs of several robots; :func:`robot_checkpoints`)."""
    skipped = skipped or {}
    robots = {sc: load_scenario(sc).robot for sc in scenarios}
    per_robot = {(ckpt, r): robot_checkpoints(ckpt, r) for _, ckpt in specs if ckpt for r in set(robots.values())}
    return [
        Job(name, sc, seed + 100_000 * ep, per_robot[(ckpt, robots[sc])][k % len(per_robot[(ckpt, robots[sc])])] if ckpt else None,
            max_cycles, trust, row)
        for sc in scenarios
        for (name, ckpt), row in zip(specs, rows)
        if (row, sc) not in skipped
        for k, seed in enumerate(seeds)
        for ep in range(episodes)
    ]


def robot_checkpoints(ckpt: str, robot: str) -> list[str]:
    """The checkpoints of ``ckpt`` (comma-separated) that act on ``robot``: those whose files name it
    and those that name no robot (:func:`coop_marl.learning.checkpoint.robot_of`), in their order.
    Empty when every one names another robot."""
    from ..learning.checkpoint import robot_of

    return [p for p in ckpt.split(",") if robot_of(p) in (None, robot)]


def _board_words(command: dict) -> str:
    from .report import named_list

    return (f"{named_list([str(p) for p in command.get('policies', [])])} on {named_list([str(s) for s in command.get('scenarios', [])])}, "
            f"seeds {' '.join(map(str, command.get('seeds', [])))}")


def check_replace(out: Path, command: dict, replace: bool = False) -> None:
    """CoopMarlError when ``out`` holds the report of another board than ``command`` (its
    ``results.json``), which this board would replace, unless ``replace``. The same board, or
    one grown from it (rows, scenarios, seeds or episodes added, the same cap), goes on: its
    finished episodes are resumed from ``episodes.jsonl``."""
    from ..errors import CoopMarlError

    try:
        old = json.loads((Path(out) / "results.json").read_text(encoding="utf-8"))["meta"]["command"]
    except (OSError, ValueError, KeyError, TypeError):
        return  # no report there (or not one of a board): nothing to replace
    grown = (set(old.get("policies", [])) <= set(command["policies"]) and set(old.get("scenarios", [])) <= set(command["scenarios"])
             and set(old.get("seeds", [])) <= set(command["seeds"]) and command["episodes"] >= old.get("episodes", 1)
             and old.get("max_cycles") == command["max_cycles"])
    if grown or replace:
        return
    cap = "" if old.get("max_cycles") == command["max_cycles"] else f", capped at {old.get('max_cycles')} steps"
    raise CoopMarlError(f"--out {str(out)!r} holds the report of another board ({_board_words(old)}{cap}); "
                        f"this one ({_board_words(command)}) would replace it: give it another --out (e.g. --out "
                        f"{Path(out) / 'mine'}), or add --replace to replace that report (its finished episodes stay in "
                        f"{STREAM} for when it is run again)")


def run_leaderboard(
    scenarios: list[str],
    policies: list[str],
    seeds: list[int],
    out: Path,
    episodes: int = 1,
    jobs: int = 1,
    max_cycles: int | None = None,
    progress: bool = True,
    backend: str = "local",
    address: str | None = None,
    trust: bool = False,
    skip_missing_zoo: bool = False,
    rank_by: str = RANK_BY,
    resume: bool = True,
    curves: list[tuple[str, str | Path]] | None = None,
    engine: str = "episodes",
    replace: bool = False,
) -> list[EpisodeResult]:
    """Run every policy on every scenario for every seed; write the reports into ``out``.

    Every policy is checked on every scenario before the first episode (:func:`check_policies`).
    ``skip_missing_zoo``: a learned policy named without a checkpoint skips the scenarios whose
    robot the model zoo has no checkpoint of (the board says so) instead of stopping the run.
    A row whose checkpoints are all of another robot than a scenario's skips that scenario (the
    board says so) when some scenario of the board is of their robot, and is an error otherwise.
    ``rank_by``: the key of a metric with a direction (:mod:`coop_marl.benchmark.metrics`).

    ``curves``: (caption, PNG) figures the page ``index.html`` shows too (the learning curves).

    ``engine="system"``: a QP row's seeds on a scenario are stepped as copies of one system
    (:mod:`coop_marl.benchmark.copies`: the same records but for the wall times; the local backend).

    Every finished episode is appended to ``out/episodes.jsonl`` at once; run again with the same
    arguments (and the same scenario contents), the board runs only the episodes that file lacks
    (``resume=False``: all afresh), so an interrupted board loses at most the episodes in flight.
    A folder with the report of another board is a CoopMarlError unless ``replace``
    (:func:`check_replace`; a board grown from it goes on).
    """
    check_rank_by(rank_by)
    check_replace(out, {"scenarios": scenarios, "policies": policies, "seeds": seeds, "episodes": episodes,
                        "max_cycles": max_cycles}, replace)
    from ..errors import PolicyError

    specs, labels = parse_rows(policies)
    skipped_specs: dict[tuple[tuple[str, str | None], str], str] = {}
    transfer: dict[tuple[str, str | None], dict[str, tuple[str, ...]]] = {}
    trained_on = check_policies(specs, scenarios, trust, skipped_specs, skip_missing_zoo, transfer)
    rows = _row_names(specs, labels)
    twice = sorted({r for r in rows if rows.count(r) > 1})
    if twice:
        raise PolicyError(f"--policies: rows {twice} are named twice; give a row its own name with NAME:LABEL=RUN[,RUN...]")
    trained = {row: trained_on[spec] for row, spec in zip(rows, specs)}
    outside = {row: transfer.get(spec, {}) for row, spec in zip(rows, specs)}
    skipped = {(row, sc): why for row, spec in zip(rows, specs) for (s, sc), why in skipped_specs.items() if s == spec}
    work = episode_jobs(specs, rows, scenarios, seeds, episodes, max_cycles, trust, skipped)
    warn_capped(scenarios, max_cycles)
    output_folder(out, "out")
    stream = EpisodeStream(out / STREAM, episode_keys(work), resume)
    # an episode stored before a record was registered (the formation records) runs again: its line is superseded
    todo = [job for job in work if job not in stream.done or not set(METRICS) <= set(stream.done[job].metrics)]
    fresh = _execute(todo, jobs, progress, backend, address, stream.add, engine)
    found = {**stream.done, **dict(zip(todo, fresh))}
    results = [found[job] for job in work]
    meta = _provenance(scenarios, policies, seeds, episodes, max_cycles, backend, engine, trained, work, todo, fresh, skipped,
                       specs, rows)
    if progress:
        print("writing the reports: tables, bootstrap intervals, plots and the page…", file=sys.stderr, flush=True)
    _write_reports(results, scenarios, rows, specs, out, meta, trained, skipped, outside, rank_by, curves)
    return results


def _provenance(scenarios, policies, seeds, episodes, max_cycles, backend, engine, trained, work, todo, fresh, skipped, specs,
                rows) -> dict:
    """What the board ran, on what and where: the json's ``meta`` before its statistics."""
    meta = {
        "package_version": __version__,
        "git_revision": _git_revision(),
        "scenario_hashes": {s: _scenario_hash(s) for s in scenarios},
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count()},
        "command": {"scenarios": scenarios, "policies": policies, "seeds": seeds, "episodes": episodes, "max_cycles": max_cycles, "backend": backend,
                    "engine": engine},
        "trained_on": {row: {sc: list(t) for sc, t in per.items()} for row, per in trained.items() if per},
        # what this command ran: the episodes it found finished in episodes.jsonl are resumed, not run
        "episodes": {"total": len(work), "run": len(todo), "resumed": len(work) - len(todo),
                     "failed": sum(r.failed is not None for r in fresh)},
    }
    meta["skipped"] = [{"policy": row, "scenario": sc, "why": why} for (row, sc), why in skipped.items()]
    meta["provenance"] = learned_provenance(specs, rows, scenarios)
    return meta


def parse_rows(policies: list[str]) -> tuple[list[tuple[str, str | None]], list[str | None]]:
    """The board's rows from ``--policies`` entries (``NAME``, ``NAME=RUN,...``, ``NAME:LABEL=RUN,...``):
    each row's (name, checkpoints) and its own label (None: named by its policy)."""
    from ..errors import PolicyError

    specs, labels = [], []
    for p in policies:
        named, _, ckpt = p.partition("=")
        name, colon, label = named.partition(":")
        if colon and not (label and ckpt):
            raise PolicyError(f"--policies {p!r}: a row's own name comes with its checkpoints, as NAME:LABEL=RUN[,RUN...] "
                              f"(e.g. {name}:mine=runs/a_s0); got {'no label' if not label else 'no checkpoint'}")
        specs.append((name, ckpt or None))
        labels.append(label or None)
    return specs, labels


def _write_reports(results: list[EpisodeResult], scenarios: list[str], rows: list[str], specs: list, out: Path, meta: dict,
                   trained: dict, skipped: dict, outside: dict, rank_by: str, curves) -> None:
    """The board's statistics into ``meta`` and its reports into ``out``: results.json and .csv, the
    Markdown, the plots and the page."""
    scores = aggregate.episode_scores(results)
    # the scenarios (by name) without the score's anchors (zero and qp_observer) on the board: no score there
    meta["anchors_missing"] = report.missing_anchors(scores, scenarios)
    grouped = aggregate.groups(scenarios)
    aggregates = {name: aggregate.aggregate(scores, rows, [str(sc) for sc in group]) for name, group in grouped.items()}
    meta["aggregates"] = {name: [aggregate.as_record(a) for a in found] for name, found in aggregates.items()}
    success = {name: aggregate.success_rates(results, rows, [str(sc) for sc in group]) for name, group in grouped.items()}
    meta["success"] = {name: [aggregate.plain(dataclasses.asdict(r)) for r in found] for name, found in success.items()}
    headroom = {name: aggregate.headroom(scores, found) for name, found in aggregates.items()}
    meta["headroom"] = {name: aggregate.plain(dataclasses.asdict(h)) for name, h in headroom.items() if h is not None}
    gaps = {fam: aggregate.generalisation(scores, rows, train, test) for fam, (train, test) in aggregate.family_splits(grouped).items()}
    meta["generalisation"] = {fam: [dataclasses.asdict(g) for g in found] for fam, found in gaps.items()}
    meta["outside_envelope"] = {row: per for row, per in outside.items() if per}
    versus = {name: found for name, tasks in grouped.items() if name.endswith(": test")
              if (found := [v for row, (n, _) in zip(rows, specs) if registry_learned(n)
                            if (v := aggregate.versus_base(scores, row, base_row(n, rows), [str(t) for t in tasks])) is not None])}
    meta["versus_base"] = {name: [dataclasses.asdict(v) for v in found] for name, found in versus.items()}
    diverging = divergence_of(results, rows, specs, grouped)
    meta["divergence"] = divergence_record(*diverging)
    report.write_json_csv(results, meta, out, scores, {(d.row, d.scenario, d.seed): d.flagged for d in diverging[1]})
    report.write_markdown(results, scenarios, rows, out, trained, skipped, rank_by, scores, aggregates, gaps, meta["outside_envelope"],
                          versus, success, headroom, diverging)
    report.write_plots(results, scenarios, rows, out)
    report.write_aggregate_plots(aggregates, out, report.policy_styles(rows))  # a row's colour and marker: the board's
    html.write_html(out, scenarios, meta, [(caption, Path(p)) for caption, p in (curves or [])])


def divergence_of(results: list[EpisodeResult], rows: list[str], specs: list[tuple[str, str | None]],
                  grouped: dict[str, list[str]]) -> tuple[dict[str, list[divergence.RowDivergence]], list[divergence.Divergence]]:
    """The divergence record of every learned row with a base (:mod:`coop_marl.benchmark.divergence`):
    per aggregate group each row's counts, and every paired episode. A row whose base is not on
    the board, or that has none (from scratch), is listed unchecked with the reason."""
    names = {row: divergence.base_of(n) for row, (n, _) in zip(rows, specs) if registry_learned(n)}
    bases = {row: (b if b in rows else None) for row, b in names.items()}
    found = divergence.divergences(results, bases)
    present = {(r.job.row, str(r.job.scenario)) for r in results}
    per_group = {name: counts for name, tasks in grouped.items()
                 if (counts := divergence.row_counts(found, bases, names, [str(t) for t in tasks], present))}
    return per_group, found


def divergence_record(per_group: dict, found: list) -> dict:
    """The divergence record as ``results.json`` holds it: the rule's thresholds, each group's
    per-row counts and every flagged episode (non-finite numbers as null)."""
    def finite(d: dict) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}

    return {"thresholds": divergence.thresholds(),
            "groups": {name: [dataclasses.asdict(c) for c in counts] for name, counts in per_group.items()},
            "flagged": [finite({**dataclasses.asdict(d), "scenario": report.scenario_label(d.scenario)}) for d in found if d.flagged]}


def registry_learned(name: str) -> bool:
    from .. import policies as registry

    return registry.is_learned(name)


def base_row(name: str, rows: list[str]) -> str | None:
    """The row of a learned policy's base on the board (``residual_ppo_observer`` → ``qp_observer``),
    or None when it has none (from scratch) or the base is not on the board."""
    from ..learning.algorithms import ALGORITHMS

    algorithm = ALGORITHMS.get(name)
    base = algorithm.base if algorithm is not None and algorithm.mode == "residual" else None
    return base if base in rows else None


def _row_names(specs: list[tuple[str, str | None]], labels: list[str | None] | None = None) -> list[str]:
    """A row name per policy: ``name:label`` when the row is given a label (``NAME:LABEL=RUN``), else
    its name, or ``name:run`` when one name comes with several unlabelled checkpoints (the first run's
    folder, with as many of its parent folders as tell it from the name's other rows: ``name:A/run``
    and ``name:B/run``)."""
    labels = labels or [None] * len(specs)
    names = [n for (n, _), label in zip(specs, labels) if label is None]
    firsts = {n: [Path(c.split(",")[0]).parts for (m, c), label in zip(specs, labels) if m == n and c and label is None]
              for n in set(names)}

    def short(n: str, parts: tuple[str, ...]) -> str:
        others = [p for p in firsts[n] if p != parts]
        k = next((k for k in range(1, len(parts)) if all(p[-k:] != parts[-k:] for p in others)), len(parts))
        return "/".join(parts[-k:])

    return [f"{n}:{label}" if label else f"{n}:{short(n, Path(c.split(',')[0]).parts)}" if c and names.count(n) > 1 else n
            for (n, c), label in zip(specs, labels)]


def warn_capped(scenarios: list[str], max_cycles: int | None) -> None:
    """One :class:`~coop_marl.errors.ScenarioWarning` for the board: the scenarios whose events
    come after the cap on the episode and never fire (the episodes give none of their own)."""
    if max_cycles is None:
        return
    import warnings

    from ..errors import ScenarioWarning

    cut = []
    for sc in scenarios:
        s = load_scenario(sc)
        late = sum(1 for ev in s.events if ev.at_step(s.dt) > max_cycles)
        if late:
            cut.append(f"{sc} ({late} of {len(s.events)})")
    if cut:
        warnings.warn(ScenarioWarning(f"episodes capped at {max_cycles} steps: in {len(cut)} of {len(scenarios)} scenarios "
                                      f"some events come after the cap and never fire: {', '.join(cut)}; each scenario's "
                                      "header on the page says which fire; raise --max-cycles to run them"), stacklevel=3)


def check_policies(specs: list[tuple[str, str | None]], scenarios: list[str], trust: bool = False,
                   skipped: dict | None = None, skip_missing_zoo: bool = True,
                   transfer: dict | None = None) -> dict[tuple[str, str | None], dict[str, tuple[str, ...]]]:
    """Raise PolicyError, before any episode, for a policy that cannot run: an unknown name, a
    checkpoint missing, given where none is taken, unsafe to load, or not fitting a scenario.

    Returns what each learned policy was trained on, per scenario (a learned name without a path
    takes the model zoo's policy for the scenario's robot); empty for the hand-written ones.
    ``skipped``: a dict that receives ``(spec, scenario) → why`` for a learned name without a path
    on a scenario whose robot the zoo lacks (when ``skip_missing_zoo``, or when the zoo has the
    name for another scenario's robot of the board: a row named in ``--policies``), and for a row whose
    checkpoints are of another robot than the scenario's while some scenario of the board is of
    theirs, instead of an error (without ``skipped`` both are errors). ``transfer``: a dict that
    receives ``spec → {scenario: what lies outside the row's training envelope}`` for the
    scenarios where some checkpoint of the row acts outside it (the board sums these up once per
    row instead of a TransferWarning per episode)."""
    import warnings

    from .. import policies as registry
    from ..control.policy import BASE_POLICIES
    from ..errors import CoopMarlError, PolicyError, TransferWarning
    from ..learning import zoo
    from ..learning.checkpoint import robot_of

    trained: dict[tuple[str, str | None], dict[str, tuple[str, ...]]] = {}
    robots = {sc: load_scenario(sc).robot for sc in scenarios}
    learned, by_robot = [], {}
    for name, ckpt in specs:
        trained[(name, ckpt)] = {}
        if name not in registry.names():
            raise PolicyError(f"--policies: unknown policy {name!r}{nearest(name, registry.names())}; registered policies "
                              f"are {registry.names()}")
        if name in BASE_POLICIES and ckpt is not None:
            raise PolicyError(f"--policies: {name}={ckpt}: {name!r} takes no checkpoint; pass it as {name}")
        if not registry.is_learned(name):
            continue
        if ckpt is None and name == "rllib":
            raise PolicyError(f"--policies: {name!r} is a learned policy and needs its checkpoint; pass {name}=PATH")
        learned.append((name, ckpt))
        # the row's checkpoints by robot, once per row (each scenario evaluates those of its robot)
        by_robot[(name, ckpt)] = {robot: robot_checkpoints(ckpt, robot) for robot in set(robots.values())} if ckpt else {}
    for sc in scenarios if learned else []:  # one world per scenario, for every row's checkpoints
        robot, env = robots[sc], None
        try:
            for name, ckpt in learned:
                if (skipped is not None and ckpt is None and (name, robot) not in zoo.available()
                        and (skip_missing_zoo or any((name, r) in zoo.available() for r in robots.values()))):
                    skipped[((name, ckpt), sc)] = f"the model zoo has no {name} checkpoint for the {robot}"
                    continue
                paths = by_robot[(name, ckpt)][robot] if ckpt else [None]
                if not paths:
                    named = ", ".join(sorted({str(robot_of(p)) for p in ckpt.split(",")}))
                    if any(by_robot[(name, ckpt)].values()) and skipped is not None:
                        skipped[((name, ckpt), sc)] = f"the row has no {robot} checkpoint (its runs are of the {named})"
                        continue
                    raise PolicyError(f"--policies {name}={ckpt} on {sc}: none of the row's checkpoints is of the {robot} "
                                      f"(they are of the {named}); add a run of the {robot} to the row, separated by a "
                                      f"comma, or leave {sc} off --scenarios")
                env = env or parallel_env(sc)  # (its own episode length: a cap would warn of its later events)
                for path in paths:
                    try:
                        with warnings.catch_warnings():  # summed up once per row on the board (``transfer``)
                            warnings.simplefilter("ignore", TransferWarning)
                            policy = registry.make(name, env, path=path, **({"trust": True} if trust else {}))
                    except CoopMarlError as e:
                        given = f"{name}={path}" if path else f"{name} (the model zoo's)"
                        raise PolicyError(f"--policies {given} on {sc}: {e}") from None
                    gaps = tuple(getattr(policy, "transfer", ()) or ())
                    if gaps and transfer is not None:
                        mine = transfer.setdefault((name, ckpt), {}).setdefault(sc, ())
                        transfer[(name, ckpt)][sc] = tuple(dict.fromkeys([*mine, *gaps]))
                    on = tuple(getattr(policy, "trained_on", ()))
                    seen = trained[(name, ckpt)].setdefault(sc, on)
                    if seen != on:
                        raise PolicyError(f"--policies {name}={ckpt}: one row's checkpoints must share their training "
                                          f"scenarios; {path} was trained on {list(on)}, the first on {list(seen)}")
        finally:
            if env is not None:
                env.close()
    return trained


def learned_provenance(specs: list[tuple[str, str | None]], rows: list[str], scenarios: list[str]) -> list[dict]:
    """Where each learned row's checkpoints come from and what they record (``policy.json``'s
    provenance): one entry per row and checkpoint, the model zoo's per robot of the board."""
    import json

    from .. import policies as registry
    from ..learning import zoo

    out = []
    robots = sorted({load_scenario(sc).robot for sc in scenarios})
    for (name, ckpt), row in zip(specs, rows):
        if not registry.is_learned(name):
            continue
        paths = ckpt.split(",") if ckpt else [str(zoo.find(name, r)) for r in robots if (name, r) in zoo.available()]
        for path in paths:
            folder = Path(path) if Path(path).is_dir() else Path(path).parent  # a run's folder, or its model.zip's
            meta_file, config_file = folder / "policy.json", folder / "config.json"
            if meta_file.is_file():
                meta = json.loads(meta_file.read_text(encoding="utf-8"))
                prov = meta.get("provenance", {})
            else:  # a trusted SB3 model.zip: its run's config.json says the same
                meta = prov = json.loads(config_file.read_text(encoding="utf-8")) if config_file.is_file() else {}
            shown = f"zoo/{Path(path).name}" if not ckpt else path
            out.append({"row": row, "checkpoint": shown, "algorithm": prov.get("algorithm", name), "robot": meta.get("robot"),
                        "trained_on": prov.get("trained_on"), "seed": prov.get("seed"), "agent_steps": prov.get("agent_steps"),
                        "hyperparams_version": prov.get("hyperparams_version"), "package_version": prov.get("package_version")})
    return out


#: how the board steps its episodes: one at a time, or a row's seeds on a scenario as copies of one system
ENGINES = ("episodes", "system")


def seed_groups(work: list[Job]) -> list[list[int]]:
    """The indices into ``work`` of each (row, scenario, checkpoint, cap) cell's jobs, in order:
    what ``--engine system`` steps as the copies of one system."""
    groups: dict[tuple, list[int]] = {}
    for k, j in enumerate(work):
        groups.setdefault((j.policy, j.scenario, j.checkpoint, j.max_cycles, j.trust, j.label), []).append(k)
    return list(groups.values())


def _run_group(jobs: list[Job]) -> list[EpisodeResult]:
    from .copies import run_seeds

    return run_seeds(jobs)


#: the steps of each row's warm-up episode (:func:`warm_up`)
WARM_UP_STEPS = 2


def warm_up_jobs(work: list[Job]) -> list[Job]:
    """A short episode (:data:`WARM_UP_STEPS` steps) of each row of ``work``, on its first scenario."""
    first: dict[tuple, Job] = {}
    for j in work:
        first.setdefault((j.policy, j.checkpoint, j.trust, j.label), dataclasses.replace(j, max_cycles=WARM_UP_STEPS))
    return list(first.values())


def warm_up(jobs: list[Job], engine: str = "episodes") -> None:
    """Run ``jobs`` (:func:`warm_up_jobs`) and drop what they measure: the first call of a compiled
    pass in a process compiles it (on a first run after an install) or loads it from numba's
    cache, and that time is then charged to no row's controller time nor to the progress bar's
    estimate. ``engine="system"``: each as two seeds stepped as copies of one system too."""
    import warnings

    from .copies import run_seeds

    with warnings.catch_warnings():  # (a 2-step cap on a scenario with later events warns of them: not the board's)
        warnings.simplefilter("ignore")
        for job in jobs:
            run_episode(job)
            if engine == "system":
                run_seeds([job, dataclasses.replace(job, seed=job.seed + 1)])


def _execute(work: list[Job], jobs: int, progress: bool, backend: str, address: str | None,
             on_result: Callable[[EpisodeResult], None] = lambda r: None, engine: str = "episodes") -> list[EpisodeResult]:
    """Every job's result, in the order of ``work``; ``on_result`` sees each as it finishes.
    ``engine="system"``: each cell's seeds as copies of one system (:mod:`coop_marl.benchmark.copies`;
    a row it cannot step runs one episode at a time), a cell to a worker with ``jobs`` > 1."""
    from tqdm import tqdm

    if engine not in ENGINES:
        from ..errors import CoopMarlError

        raise CoopMarlError(f"engine = {engine!r}; expected one of {list(ENGINES)}")
    if engine == "system" and backend != "local":
        from ..errors import CoopMarlError

        raise CoopMarlError(f"engine = 'system' steps a cell's seeds in one process; backend {backend!r} runs one episode per task")
    warm = warm_up_jobs(work) if backend == "local" else []
    if warm:
        if progress:
            print(f"warming up: a {WARM_UP_STEPS}-step episode of each of the {len(warm)} rows, not measured (the first run "
                  "after an install compiles the numba kernels, about a minute; later runs load them)…", file=sys.stderr, flush=True)
        warm_up(warm, engine)
    bar = tqdm(total=len(work), desc="episodes", disable=not progress, file=sys.stderr)

    def done(result: EpisodeResult) -> EpisodeResult:
        on_result(result)
        bar.update()
        return result

    if not work:
        results = []
    elif engine == "system" and backend == "local":
        results = [None] * len(work)
        groups = seed_groups(work)
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs, initializer=warm_up, initargs=(warm, engine)) as pool:
                futures = {pool.submit(_run_group, [work[k] for k in g]): g for g in groups}
                for f in as_completed(futures):
                    for k, r in zip(futures[f], f.result()):
                        results[k] = done(r)
        else:
            for g in groups:
                for k, r in zip(g, _run_group([work[k] for k in g])):
                    results[k] = done(r)
    elif backend == "ray":
        results = run_on_ray(work, address, on_result=done)
    elif jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs, initializer=warm_up, initargs=(warm, engine)) as pool:
            futures = {pool.submit(run_episode, job): k for k, job in enumerate(work)}
            results = [None] * len(work)
            for f in as_completed(futures):
                results[futures[f]] = done(f.result())
    else:
        results = [done(run_episode(job)) for job in work]
    bar.close()
    return results


#: the file of a board's finished episodes, one JSON line each after a header line
STREAM = "episodes.jsonl"


def episode_keys(work: list[Job]) -> dict[Job, str]:
    """Job → what makes its episode: the job, its scenario's content, its checkpoint's files (the
    model zoo's for a learned policy named without one) and the package version. An episode on
    disk under another key (a scenario edited, a checkpoint retrained) is run again."""
    from ..learning import zoo

    digests = {sc: load_scenario(sc).digest() for sc in sorted({j.scenario for j in work})}
    weights: dict[str, str] = {}

    def files(folders: list[str]) -> str:
        h = hashlib.sha256()
        for folder in folders:
            for f in sorted(Path(folder).glob("*")) if Path(folder).is_dir() else [Path(folder)]:
                if f.is_file() and f.suffix in (".json", ".safetensors", ".zip"):
                    h.update(f.read_bytes())
        return h.hexdigest()[:16]

    def weights_of(job: Job) -> str:
        if job.checkpoint is None and not registry_learned(job.policy):
            return ""
        where = job.checkpoint or "zoo"
        if where not in weights:
            weights[where] = files([job.checkpoint] if job.checkpoint else [str(p) for p in zoo.available().values()])
        return weights[where]

    def key(job: Job) -> str:
        blob = json.dumps([dataclasses.astuple(job), digests[job.scenario], weights_of(job), __version__])
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    return {job: key(job) for job in work}


class EpisodeStream:
    """``out/episodes.jsonl``: a header line, then one finished episode a line, each flushed to disk
    as it comes and stored with its key (:func:`episode_keys`). Opened with ``resume``, the episodes
    whose key is the one ``keys`` gives their job are :attr:`done`; an episode under another key is
    dropped (it runs again); one of a job not in ``keys`` stays in the file for a later board that
    has it; a line cut short by a kill is dropped. Without ``resume`` the file starts afresh."""

    FORMAT = 2

    def __init__(self, path: Path, keys: dict[Job, str], resume: bool = True):
        self.path, self.keys, self.done = path, keys, {}
        lines = path.read_text(encoding="utf-8").splitlines() if resume and path.is_file() else []
        try:
            same = bool(lines) and json.loads(lines[0]).get("format") == self.FORMAT
        except (json.JSONDecodeError, AttributeError):
            same = False
        kept = []
        for line in lines[1:] if same else []:
            try:
                d = json.loads(line)
                result = _result_from(d)
                stored = d["key"]
            except (json.JSONDecodeError, KeyError, TypeError):
                continue  # cut short by an interruption
            if result.job in keys:
                if keys[result.job] != stored:
                    continue  # made by another scenario content, checkpoint or version: run again
                self.done[result.job] = result
            kept.append(line)
        with path.open("w", encoding="utf-8") as f:  # the header and the whole lines only
            f.write("\n".join([json.dumps({"format": self.FORMAT}), *kept]) + "\n")

    def add(self, result: EpisodeResult) -> None:
        if result.failed is not None:  # tried again on a resume
            return
        with self.path.open("a", encoding="utf-8") as f:
            f.write(json.dumps({"key": self.keys[result.job], "job": dataclasses.asdict(result.job), "metrics": result.metrics,
                                "error_curve": result.error_curve, "mu_curve": result.mu_curve, "dt": result.dt}) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.done[result.job] = result


def _result_from(d: dict) -> EpisodeResult:
    return EpisodeResult(Job(**d["job"]), d["metrics"], d["error_curve"], d["mu_curve"], None, d["dt"])


def resolve_scenarios(items: list[str] | None, quick: bool) -> list[str]:
    """Names, paths, tags (``benchmark``, ``quick``, ``large``…), family draws (``channel:17``) and
    splits (``channel:test``: the published test draws; ``channel:train``: the first 24 of the train
    split) → scenario names/paths, every one loaded (and so validated) here: a bad one is a
    CoopMarlError before any episode runs."""
    from ..errors import CoopMarlError

    if not items:
        return list_scenarios("quick" if quick else "benchmark")
    bundled = list_scenarios()
    out = []
    for item in items:
        spec = None
        if item not in bundled and not Path(item).is_file() and (":" in item or "-v" in item):
            try:
                spec = parse_name(item)  # the check every door makes
            except CoopMarlError as e:
                raise CoopMarlError(f"--scenarios {item}: {e}") from None
        if spec is not None and spec.kind in ("test", "train"):
            if spec.robot:
                raise CoopMarlError(f"--scenarios {item}: the train split for one robot is for training (a new draw every "
                                    f"reset); the board scores fixed draws: --scenarios {spec.family}:train (its first 24 "
                                    f"draws) or {spec.family}:test")
            out += split_names(item)  # a family's test split, or a sample of its train split
        elif spec is not None or item in bundled or Path(item).is_file():
            out.append(item)
        else:
            tagged = list_scenarios(item)
            if not tagged:
                tags = sorted({t for name in bundled for t in load_scenario(name).tags})
                splits = [f"{f}:test" for f in list_families()]
                near = nearest(item, [*bundled, *tags]) or nearest(item, splits) or nearest(item, list_families(), "the family ")
                raise CoopMarlError(f"--scenarios: {item!r}{near} is neither a bundled scenario, an existing file nor a tag, "
                                    f"nor a family's draw or split; scenarios are {bundled}, tags {tags}, family splits "
                                    f"{splits} (and FAMILY:train, FAMILY:SEED)")
            out += tagged
    kept, by_digest, by_name = [], {}, {}
    for item in out:
        try:
            scenario = load_scenario(item)
        except CoopMarlError as e:
            raise CoopMarlError(f"--scenarios {item}: {e}") from None
        digest = scenario.digest()
        if digest in by_digest:  # the same scenario again (a tag and a name, a name and its file): the same episodes
            print(f"--scenarios: {item} is {by_digest[digest]} again; it runs once", file=sys.stderr)
            continue
        if scenario.name in by_name:
            raise CoopMarlError(f"--scenarios {item}: its name {scenario.name!r} is {by_name[scenario.name]}'s too, with other "
                                "values; the board keys its rows by name: give one of them another name")
        by_digest[digest], by_name[scenario.name] = item, item
        kept.append(item)
    return kept


def summary(out: Path, top: int = 3) -> str:
    """The main job's short stdout: each aggregate group's rows ranked by IQM with its interval
    and P(improvement over qp_observer) (rows whose IQM and interval read the same share a rank,
    marked =), or, on a board without the anchors, why there is no score and each scenario's
    first ``top`` rows by the order it was ranked by."""
    import json
    import math

    from .report import anchors_note, format_score, marked, plural, ranked

    data = json.loads((out / "results.json").read_text(encoding="utf-8"))
    meta = data["meta"]
    lines = []

    def iqm(a: dict) -> str:
        return format_score(*(math.nan if v is None else v for v in a["iqm"]))

    for name, rows in (meta.get("aggregates") or {}).items():
        if not rows:
            continue
        lines.append(f"{name} ({plural(len(rows[0]['scenarios']), 'scenario')} × {plural(rows[0]['runs'], 'run')}): IQM of the "
                     "normalised score [95% CI], P(improvement over qp_observer)")
        order = [a["policy"] for a in rows]
        ranks = ranked([a for a in rows if not a.get("privileged")], lambda a: a["iqm"][0], iqm, lambda a, order=order: order.index(a["policy"]))
        for label, a in [*ranks, *(("–", a) for a in rows if a.get("privileged"))]:
            imp, point = a["probability_of_improvement"], a["iqm"]
            shown = label if label == "–" else label + ("" if label.endswith("=") else ".")
            lines.append(f"  {shown:>4} {marked(a['policy']):<28} {point[0]:7.1f} " + (f"[{point[1]:.1f}, {point[2]:.1f}]" if point[1] is not None else "(one run: no interval)")
                         + ((f"   {imp[0]:.2f} [{imp[1]:.2f}, {imp[2]:.2f}]" if imp[1] is not None else f"   {imp[0]:.2f}") if imp else "   –"))
        room = (meta.get("headroom") or {}).get(name)
        if room:
            h = room["headroom"]
            lines.append(f"  headroom: {room['ceiling']} − {room['best']} = {h[0]:.1f} " + (f"[{h[1]:.1f}, {h[2]:.1f}]" if h[1] is not None else "(one run: no interval)"))
        solved = [r["row"] for r in (meta.get("success") or {}).get(name, []) if r["solved"]]
        lines.append(f"  solved (success on ≥ 95% of runs) by: {', '.join(marked(r) for r in solved)}" if solved else "  solved by no row")
    note = anchors_note(meta.get("anchors_missing") or [], len(meta["command"]["scenarios"]), meta["command"]["policies"])
    diverging = divergence_lines(meta.get("divergence") or {})
    if lines:
        return "\n".join(lines + ([note] if note else []) + diverging)
    from .html import markdown_tables

    lines = [note] if note else []
    for heading, head, rows in markdown_tables((out / "leaderboard.md").read_text(encoding="utf-8")):
        if head[:2] == ["rank", "policy"] and "IQM" not in head:
            lines.append(f"{heading}: " + ", ".join(f"{r[0]}{'' if r[0].endswith('=') else '.'} {r[1]}" for r in rows[:top] if r[0] != "–"))
    return "\n".join(lines + diverging)


def divergence_lines(record: dict) -> list[str]:
    """One stdout line per learned row with a diverging episode on the board (``results.json``'s
    divergence record), summed over its groups; none when no row diverges."""
    rows: dict[str, list[int]] = {}
    for counts in (record.get("groups") or {}).values():
        for c in counts:
            if not c["note"]:
                mine = rows.setdefault(c["row"], [0, 0, 0, 0])
                for k, key in enumerate(("flagged", "checked", "growing", "above_base")):
                    mine[k] += c[key]
    multiple = (record.get("thresholds") or {}).get("multiple", 2.0)
    bases = {c["row"]: c["base"] for counts in (record.get("groups") or {}).values() for c in counts}
    return [f"divergence: {row} diverges from its base {bases[row]} on {flagged} of {checked} episodes ({growing} growing, "
            f"{above} ending above {multiple:g}× the base's final error; the page's 'Divergence' lists them)"
            for row, (flagged, checked, growing, above) in rows.items() if flagged]


def check_rank_by(key: str) -> None:
    """CoopMarlError unless ``key`` is a metric with a direction to rank by."""
    from ..errors import CoopMarlError

    rankable = ["score", *(k for k, m in METRICS.items() if m.higher_is_better is not None)]
    if key not in rankable:
        raise CoopMarlError(f"--rank-by {key!r}: expected a metric with a direction, one of {rankable}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..argtypes import whole

    parser.add_argument("--scenarios", nargs="*", help="names, paths or tags (default: tag 'benchmark', or 'quick')")
    parser.add_argument("--policies", nargs="*", default=None, help="names; learned ones take the model zoo's checkpoint, or name=RUN for your own, or "
                        "name=RUN1,RUN2,... for one row over several training seeds (evaluation seed k on run k mod "
                        "the count of the scenario's robot), name:LABEL=RUN,... to name the row "
                        f"(default: {' '.join(DEFAULT_POLICIES)})")
    parser.add_argument("--runs", type=Path, default=None, metavar="FOLDER",
                        help="a training campaign's folder (coop-marl train --out): one learned row per algorithm over its "
                        "complete runs, of every robot (a scenario evaluates its robot's runs), beside --policies (default "
                        f"then: {' '.join(HAND_WRITTEN)}) and in place of the model zoo's; --seeds then defaults to one per run")
    parser.add_argument("--seeds", nargs="+", type=whole(0), default=None,
                        help="seeds, whole numbers >= 0 (default: 0 1 2; --quick: 0 1; --runs: 0 … one less than the most runs of a row)")
    parser.add_argument("--episodes", type=whole(1), default=1, help="episodes per seed (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    parser.add_argument("--quick", action="store_true", help=f"quick suite, 2 seeds, episodes capped at {QUICK_MAX_CYCLES} steps")
    parser.add_argument("--jobs", type=whole(1), default=1, help="local worker processes (default: %(default)s)")
    parser.add_argument("--max-cycles", type=whole(1), default=None, help="cap every episode at this many steps")
    parser.add_argument("--backend", choices=["local", "ray"], default="local", help="run episodes here or as Ray tasks")
    parser.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    parser.add_argument("--engine", choices=list(ENGINES), default="episodes",
                        help="'system': a QP row's seeds on a scenario stepped as copies of one system (the same records "
                        "but for the wall times; the local backend); default: %(default)s, one episode at a time")
    parser.add_argument("--trust-checkpoint", action="store_true",
                        help="allow checkpoints that are pickles (SB3 model.zip, RLlib folders): loading one runs its "
                        "author's code, so only for files you trust (default: data-only checkpoints only)")
    parser.add_argument("--rank-by", default=RANK_BY, metavar="METRIC",
                        help="the metric the rows are ranked by (default: %(default)s; the metrics' keys are in results.csv)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.add_argument("--restart", action="store_true", help=f"run every episode afresh instead of resuming from {STREAM}")
    parser.add_argument("--replace", action="store_true",
                        help="replace the report of another board in --out (refused without it; a board grown from the "
                        f"one there, by rows, scenarios, seeds or episodes, goes on as it is and resumes from {STREAM})")


def ran_summary(episodes: dict, seconds: float) -> str:
    """The board's count line: the episodes run here (and failed) apart from those resumed from
    ``episodes.jsonl``, which did not run again."""
    ran = f"{episodes['run']} run ({episodes['failed']} failed) in {seconds:.1f} s"
    if not episodes["resumed"]:
        return f"{episodes['total']} episodes: {ran}"
    return f"{episodes['total']} episodes: {episodes['resumed']} resumed from {STREAM}, {ran}"


def main(args: argparse.Namespace) -> int:
    from ..errors import CoopMarlError

    if args.engine == "system" and args.backend == "ray":
        raise CoopMarlError("--engine system steps a cell's seeds in one process (here, or --jobs workers); the Ray backend "
                            "runs one episode per task: leave --engine out, or use --backend local")
    if args.backend == "ray" and importlib.util.find_spec("ray") is None:
        raise CoopMarlError("--backend ray needs Ray: pip install 'coop-marl[ray]'")
    if args.address is not None and args.backend != "ray":
        raise CoopMarlError(f"--address {args.address!r} is for the Ray backend; add --backend ray, or leave --address out")
    if args.out.exists() and not args.out.is_dir():
        raise CoopMarlError(f"--out {str(args.out)!r} is a file; give a folder for the reports")
    if args.policies is not None and not args.policies:
        raise CoopMarlError("--policies was given no policy; name some (e.g. --policies qp zero) or leave it out")
    scenarios = resolve_scenarios(args.scenarios, args.quick)
    curves = None
    if args.runs is not None:
        from ..learning.train import plot_curves

        complete, unfinished = campaign_runs(args.runs)
        learned, most = campaign_rows(args.runs, complete)
        for run in unfinished:
            print(f"--runs: {run} is unfinished and left off the board (coop-marl train resumes it)", file=sys.stderr)
        policies = [*(args.policies or HAND_WRITTEN), *learned]
    else:
        policies = args.policies or list(default_policies())
        most = 0
    seeds = args.seeds if args.seeds is not None else ([0, 1] if args.quick else list(range(most)) if most else [0, 1, 2])
    if len(set(seeds)) < len(seeds):
        raise CoopMarlError(f"--seeds {seeds} repeats a seed; a seed twice is the same episode twice")
    max_cycles = args.max_cycles if args.max_cycles is not None else (QUICK_MAX_CYCLES if args.quick else None)
    check_replace(args.out, {"scenarios": scenarios, "policies": policies, "seeds": seeds, "episodes": args.episodes,
                             "max_cycles": max_cycles}, args.replace)
    if args.runs is not None:
        output_folder(args.out)
        runs = [p for per in complete.values() for group in per.values() for p in group]
        curves = [(f"Learning curves of the campaign in {args.runs}", plot_curves(runs, args.out / "curves.png"))]
    t0 = time.perf_counter()
    results = run_leaderboard(scenarios, policies, seeds, args.out, args.episodes, args.jobs, max_cycles,
                              not args.no_progress, args.backend, args.address, args.trust_checkpoint,
                              skip_missing_zoo=args.policies is None and args.runs is None, rank_by=args.rank_by,
                              resume=not args.restart, curves=curves, engine=args.engine, replace=args.replace)
    failed = [r for r in results if r.failed is not None]
    meta = json.loads((args.out / "results.json").read_text(encoding="utf-8"))["meta"]
    outside = meta.get("outside_envelope") or {}
    for row, per in outside.items():  # once per row, not a TransferWarning per episode
        print(f"{row}: outside its training envelope on {len(per)} of {len(scenarios)} scenarios (the page's 'Outside the "
              "training envelope' says where and why)", file=sys.stderr)
    print(summary(args.out))
    print(f"{ran_summary(meta['episodes'], time.perf_counter() - t0)}; reports in {args.out}/: "
          "index.html (the page: every table, plot and provenance), leaderboard.md, results.json, results.csv, plots/")
    for r in failed:
        print(f"failed: {r.job.row} on {r.job.scenario}, seed {r.job.seed}: {r.failed}", file=sys.stderr)
    return 1 if failed else 0
