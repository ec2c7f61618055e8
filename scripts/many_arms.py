"""The many-arms rows of ``coop-marl bench`` alone: build time, RSS and ``qp_observer``'s step per
arm of a kinematic iiwa line of 100, 1,000 and 10,000 arms, each in a fresh process.

    python scripts/many_arms.py                  # 100, 1,000 and 10,000 arms (some 2 minutes here)
    python scripts/many_arms.py --sizes 100,300  # a quick look
"""

from __future__ import annotations

import argparse
import json

from coop_marl.benchmark.bench import many_arms

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,1000,10000")
    parser.add_argument("--steps", type=int, default=200, help="steps of a batch at 100 arms (fewer for more arms: as many arm-steps)")
    args = parser.parse_args()
    rows = many_arms(tuple(int(x) for x in args.sizes.split(",")), args.steps)
    ref = next((x for x in rows if x["arms"] == 100), rows[0])
    for x in rows:
        x["per_arm_step_over_100"] = x["step_per_arm_s"] / ref["step_per_arm_s"]
    print(json.dumps(rows, indent=1))
