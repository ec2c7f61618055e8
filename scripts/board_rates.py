"""The board's episodes as copies of one system against one at a time, in one sitting:
``qp_observer`` on ring4 over 16 evaluation seeds of 300 steps (``coop-marl leaderboard --engine
system``; ``coop_marl.benchmark.bench.board_rates``; ``coop-marl bench`` has the same row).

    python scripts/board_rates.py                        # some 2 minutes here
    python scripts/board_rates.py --seeds 4 --steps 50   # a quick look
"""

from __future__ import annotations

import argparse
import json

from coop_marl.benchmark.bench import board_rates

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=16, help="evaluation seeds: the copies of the system")
    parser.add_argument("--steps", type=int, default=300, help="steps of an episode")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (the median is reported)")
    args = parser.parse_args()
    print(json.dumps(board_rates(args.seeds, args.steps, args.rounds), indent=1))
