"""P(A > B) between two rows of a finished board: the probability that a run of row A scores
above a run of row B on a scenario, averaged over the board's scenarios where both have scores,
with its 95% stratified-bootstrap interval (rliable), beside each row's IQM and mean score.

    python scripts/compare_rows.py BOARD ROW_A ROW_B [ROW_A2 ROW_B2 ...]

BOARD is a leaderboard's ``--out`` folder (its ``episodes.jsonl``); rows are named as on the board
(``name`` or ``name:LABEL``). Scores are the board's (0 = zero, 100 = qp_observer).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from coop_marl.benchmark.aggregate import episode_scores, improvement
    from coop_marl.benchmark.leaderboard import read_episodes

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("board", type=Path)
    parser.add_argument("rows", nargs="+", help="pairs of rows: A B [A2 B2 ...]")
    args = parser.parse_args(argv)
    if len(args.rows) % 2:
        parser.error(f"rows: {len(args.rows)} names given; expected pairs A B")
    try:
        results = read_episodes(args.board)
    except FileNotFoundError as e:
        parser.error(str(e))
    scores = episode_scores(results)
    print("| A | B | P(A > B) [95% CI] | mean score A | mean score B | scenarios × runs |\n|---|---|---:|---:|---:|---:|")
    for a, b in zip(args.rows[::2], args.rows[1::2]):
        p, lo, hi = improvement(scores, a, b)
        mean = {r: np.mean([v for (x, _, _), v in scores.items() if x == r]) for r in (a, b)}
        tasks = {sc for (x, sc, _) in scores if x == a}
        runs = len({s for (x, _, s) in scores if x == a})
        print(f"| {a} | {b} | {p:.2f} [{lo:.2f}, {hi:.2f}] | {mean[a]:.1f} | {mean[b]:.1f} | {len(tasks)} × {runs} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
