"""The leaderboard of a training campaign: every algorithm's runs as one row over its training
seeds (evaluation seed k on the run of seed k), beside the QP family and the anchors.

    python scripts/campaign_board.py runs/campaign --out results/campaign [--scenarios ...] [--jobs 2]

Runs are grouped by (algorithm, training set); a group's row is ``algorithm=RUN_s0,RUN_s1,...``
and the board runs as many evaluation seeds as the largest group has runs, so every run is
evaluated once per scenario and the aggregates' runs are the training seeds. Without
``--scenarios`` the board is the groups' training scenarios. The campaign's learning curves
(``curves.png``, redrawn here from every run) are shown on the page.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from coop_marl.benchmark.leaderboard import campaign_runs, run_leaderboard
from coop_marl.learning.train import plot_curves

#: the hand-written rows beside the learned ones: the anchors, the QPs the residuals act on, the channel-aware one
HAND_WRITTEN = ("qp_observer", "qp_aware", "qp", "zero")


def groups(folder: Path) -> dict[tuple[str, str], list[Path]]:
    """(algorithm, training label) → its complete runs, by seed."""
    return {(a, label): runs for a, per in campaign_runs(folder)[0].items() for label, runs in per.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, help="the campaign's run folder (coop-marl train --out)")
    parser.add_argument("--out", type=Path, required=True, help="the board's folder")
    parser.add_argument("--label", default=None, help="only the runs of this training label (a scenario or a mix, names joined by +)")
    parser.add_argument("--scenarios", nargs="*", default=None, help="the board's scenarios (default: the training scenarios)")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    found = {k: v for k, v in groups(args.runs).items() if args.label is None or k[1] == args.label}
    if not found:
        raise SystemExit(f"no complete run in {args.runs}" + (f" with label {args.label!r}" if args.label else ""))
    labels = {label for _, label in found}
    if len(labels) > 1 and args.scenarios is None:
        raise SystemExit(f"runs of several training sets {sorted(labels)}: pass --label or --scenarios")
    scenarios = args.scenarios or next(iter(labels)).split("+")
    policies = [*HAND_WRITTEN, *(f"{algorithm}={','.join(map(str, runs))}" for (algorithm, _), runs in found.items())]
    seeds = list(range(max(len(v) for v in found.values())))
    args.out.mkdir(parents=True, exist_ok=True)
    curves = plot_curves([p for runs in found.values() for p in runs], args.out / "curves.png")
    run_leaderboard(scenarios, policies, seeds, args.out, jobs=args.jobs, progress=False,
                    curves=[("Learning curves of the campaign", curves)])
    print((args.out / "leaderboard.md").read_text(encoding="utf-8").split("\n## ")[1][:4000])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
