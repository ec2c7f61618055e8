"""The vector engine's collection rate against one ParallelEnv + ``qp`` in one sitting: the vector
env in residual mode with zero actions on ring4, its copies as one system (``engine="system"``) at
16 and 64 copies and each its own env (``engine="copies"``) at 16, timed in alternating blocks
(``coop_marl.benchmark.bench.engine_rates``; ``coop-marl bench`` has the same rows).

    python scripts/engine_rates.py              # some 2 minutes here
    python scripts/engine_rates.py --steps 800  # a quick look
"""

from __future__ import annotations

import argparse
import json

from coop_marl.benchmark.bench import engine_rates

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8000, help="agent-steps of the reference in all its blocks")
    args = parser.parse_args()
    print(json.dumps(engine_rates(args.steps), indent=1))
