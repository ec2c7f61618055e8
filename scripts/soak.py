"""Soak test: a long seeded rollout on the faults scenario, watching for trouble.

    python scripts/soak.py [--agent-steps 1000000] [--policies qp random] [--cycles 1000]

Reports, per policy: agent-steps, episodes, violations (joint-angle or velocity limit, or a
distance below d_safe), NaNs in observations or rewards, QP elastic/failed counts, and the
process RSS over time; then RSS over ``--cycles`` env construct/reset/close cycles.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import coop_marl
from coop_marl import policies
from coop_marl.benchmark.bench import _rss_mb
from coop_marl.benchmark.metrics import is_violation
from coop_marl.control.controller import QP_STATUS


def soak(scenario: str, policy_name: str, agent_steps: int, seed: int = 0) -> dict:
    env = coop_marl.parallel_env(scenario)
    policy = policies.make(policy_name, env, **({"seed": seed} if policy_name == "random" else {}))
    counts = dict(agent_steps=0, episodes=0, violations=0, nan=0, elastic=0, failed=0)
    rss = [(0, _rss_mb())]
    t0 = time.perf_counter()
    episode = 0
    while counts["agent_steps"] < agent_steps:
        obs, _ = env.reset(seed=seed + episode)
        policy.reset(seed + episode)
        while env.agents:
            obs, rewards, _, _, infos = env.step(policy(obs))
            counts["agent_steps"] += len(infos)
            counts["nan"] += sum(not np.all(np.isfinite(o)) for o in obs.values()) + sum(not np.isfinite(r) for r in rewards.values())
            for i in infos.values():
                counts["violations"] += is_violation(i)
                counts["elastic"] += i.get("qp_status") == QP_STATUS.index("elastic")
                counts["failed"] += i.get("qp_status") == QP_STATUS.index("failed")
        episode += 1
        counts["episodes"] = episode
        rss.append((counts["agent_steps"], _rss_mb()))
    env.close()
    counts["seconds"] = time.perf_counter() - t0
    counts["rss_mb"] = rss
    return counts


def cycles(n: int) -> list[float]:
    out = []
    for k in range(n):
        env = coop_marl.parallel_env("ring4")
        env.reset(seed=k)
        env.close()
        if k % max(1, n // 10) == 0 or k == n - 1:
            out.append(_rss_mb())
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="faults8")
    parser.add_argument("--agent-steps", type=int, default=1_000_000)
    parser.add_argument("--policies", nargs="*", default=["qp", "random"])
    parser.add_argument("--cycles", type=int, default=1000)
    args = parser.parse_args(argv)
    for name in args.policies:
        r = soak(args.scenario, name, args.agent_steps)
        rss = r.pop("rss_mb")
        print(f"{name}: {r}")
        marks = rss[:: max(1, len(rss) // 8)] + [rss[-1]]
        print("  RSS [MB] over agent-steps: " + ", ".join(f"{s:,}: {m:.0f}" for s, m in marks))
    if args.cycles:
        t0 = time.perf_counter()
        rss = cycles(args.cycles)
        print(f"{args.cycles} construct/reset/close cycles in {time.perf_counter() - t0:.0f} s; RSS [MB]: "
              + ", ".join(f"{m:.0f}" for m in rss))


if __name__ == "__main__":
    main()
