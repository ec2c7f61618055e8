"""Instructions per env step, counted by valgrind's callgrind: a measure that does not move with
the machine's speed, for comparing two commits (this workplace's machines change speed by 2×
from day to day). Each count is (run of N steps − run of 0 steps) / N, after a run that fills
numba's cache for valgrind's CPU (numba caches per CPU, and valgrind's is not the host's).

    python scripts/step_instructions.py [--steps 6000] [--policy none|qp|qp_observer]
    PYTHONPATH=/path/to/other/checkout python scripts/step_instructions.py   # the other commit
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

RUN = """
import sys, numpy as np, coop_marl
from coop_marl import policies
scn, pol, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
env = coop_marl.parallel_env(scn, max_cycles=10**9)
p = policies.make(pol, env) if pol != "none" else None
obs, _ = env.reset(seed=0)
zero = {a: np.zeros(env.robot.dof) for a in env.agents}
for _ in range(n):
    obs, *_ = env.step(p(obs) if p else zero)
"""


def instructions(scenario: str, policy: str, steps: int) -> int:
    out = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable, "-c", RUN,
                          scenario, policy, str(steps)], capture_output=True, text=True, check=True)
    return int(re.search(r"Collected : (\d+)", out.stderr).group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="ring4")
    parser.add_argument("--policy", default="none")
    parser.add_argument("--steps", type=int, default=6000)
    args = parser.parse_args()
    instructions(args.scenario, args.policy, 2)  # numba's cache for valgrind's CPU
    start = instructions(args.scenario, args.policy, 0)
    total = instructions(args.scenario, args.policy, args.steps)
    print(f"{args.scenario} {args.policy}: {(total - start) / args.steps:,.0f} instructions per step")


if __name__ == "__main__":
    main()
