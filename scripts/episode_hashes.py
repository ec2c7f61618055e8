"""Hash whole episodes (observations, rewards, infos without wall-clock entries) of bundled
scenarios under several policies: run it on two commits and compare the output to show that a
change kept episodes bit for bit.

    python scripts/episode_hashes.py --steps 300 > a.txt   # on each commit, then: diff a.txt b.txt
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from coop_marl import parallel_env, policies
from coop_marl.task.scenario import list_scenarios

TIMED = {"qp_solve_time"}


def episode_hash(scenario: str, policy: str, steps: int, seed: int = 0, skip: frozenset = frozenset()) -> str:
    env = parallel_env(scenario)
    pol = policies.make(policy, env)
    obs, infos = env.reset(seed=seed)
    pol.reset(seed)
    h = hashlib.sha256()
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, term, trunc, infos = env.step(pol(obs))
        for a in sorted(obs):
            h.update(a.encode())
            h.update(np.ascontiguousarray(obs[a]).tobytes())
            h.update(np.float64(rew[a]).tobytes())
            for k in sorted(infos[a]):
                if k not in TIMED and k not in skip:
                    h.update(f"{k}={infos[a][k]!r}".encode())
    env.close()
    return h.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--policies", default="qp,qp_observer,qp_central,random,residual_ppo_observer")
    parser.add_argument("--scenarios", default=",".join(n for n in list_scenarios() if not n.endswith("100")))
    parser.add_argument("--skip-info", default="", help="info entries left out (those one side does not have)")
    args = parser.parse_args()
    skip = frozenset(filter(None, args.skip_info.split(",")))
    for s in args.scenarios.split(","):
        for p in args.policies.split(","):
            try:
                digest = episode_hash(s, p, args.steps, skip=skip)
            except Exception as e:  # a policy without a checkpoint for this robot
                digest = f"error {type(e).__name__}"
            print(f"{s:14s} {p:24s} {digest}", flush=True)


if __name__ == "__main__":
    main()
