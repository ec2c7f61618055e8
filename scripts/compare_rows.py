"""P(A > B) between two rows of a finished board: the probability that a run of row A scores
above a run of row B on a scenario, averaged over the scenarios where both have scores, with its
95% stratified-bootstrap interval (rliable), beside each row's mean score.

    python scripts/compare_rows.py BOARD ROW_A ROW_B [ROW_A2 ROW_B2 ...]

BOARD is a leaderboard's ``--out`` folder (its ``results.csv``: the episodes' normalised scores,
0 = zero, 100 = qp_observer); rows are named as on the board (``name`` or ``name:LABEL``).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def board_scores(board: Path) -> dict[tuple[str, str, int], float]:
    """(row, scenario, seed) → the episode's score, from ``board/results.csv``."""
    with (board / "results.csv").open(encoding="utf-8", newline="") as f:
        return {(r["policy"], r["scenario"], int(r["seed"])): float(r["value"]) for r in csv.DictReader(f) if r["metric"] == "score"}


def main(argv: list[str] | None = None) -> int:
    from coop_marl.benchmark.aggregate import improvement

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("board", type=Path)
    parser.add_argument("rows", nargs="+", help="pairs of rows: A B [A2 B2 ...]")
    args = parser.parse_args(argv)
    if len(args.rows) % 2:
        parser.error(f"rows: {len(args.rows)} names given; expected pairs A B")
    if not (args.board / "results.csv").is_file():
        parser.error(f"{args.board / 'results.csv'}: no such file; expected a board's folder (coop-marl leaderboard --out)")
    scores = board_scores(args.board)
    print("| A | B | P(A > B) [95% CI] | mean score A | mean score B | scenarios × runs |\n|---|---|---:|---:|---:|---:|")
    for a, b in zip(args.rows[::2], args.rows[1::2]):
        try:
            p, lo, hi = improvement(scores, a, b)
        except ValueError as e:
            parser.error(f"{e} (rows on the board: {', '.join(sorted({r for r, _, _ in scores}))})")
        mean = {r: np.mean([v for (x, _, _), v in scores.items() if x == r]) for r in (a, b)}
        tasks = {sc for (x, sc, _) in scores if x == a} & {sc for (x, sc, _) in scores if x == b}
        runs = len({s for (x, _, s) in scores if x == a})
        print(f"| {a} | {b} | {p:.2f} [{lo:.2f}, {hi:.2f}] | {mean[a]:.1f} | {mean[b]:.1f} | {len(tasks)} × {runs} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
