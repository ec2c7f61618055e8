"""One seeded QP episode per bundled scenario: the suite's table.

    python scripts/scenario_table.py [--seed 0] [--scenarios ring4 line8 ...]

Columns: arms, communication links, informed arms, the QP policy's final tracking error
(worst active arm) [m], mean μ, violations (joint-angle + joint-velocity limits and distances
below d_safe, counted per agent-step), QP elastic/failed agent-steps, wall time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import coop_marl
from coop_marl import policies
from coop_marl.benchmark.metrics import is_violation
from coop_marl.control.controller import QP_STATUS


def episode(name: str, seed: int) -> dict:
    env = coop_marl.parallel_env(name)
    policy = policies.make("qp", env)
    obs, infos = env.reset(seed=seed)
    mu, violations, elastic, failed = [], 0, 0, 0
    last = infos
    t0 = time.perf_counter()
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        for i in infos.values():
            mu.append(i["manipulability"])
            violations += is_violation(i)
            elastic += i.get("qp_status") == QP_STATUS.index("elastic")
            failed += i.get("qp_status") == QP_STATUS.index("failed")
        last = {**last, **infos}
    wall = time.perf_counter() - t0
    active = [a for a, on in zip(env.possible_agents, env.schedule.active) if on]
    row = dict(
        scenario=env.scenario.id,
        arms=env.scenario.num_arms,
        links=env.topology.num_links,
        informed=list(env.scenario.informed),
        final_error=max(last[a]["tracking_error"] for a in active),
        mean_mu=float(np.mean(mu)),
        violations=int(violations),
        elastic=int(elastic),
        failed=int(failed),
        steps=env.scenario.max_cycles,
        wall=wall,
    )
    env.close()
    return row


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenarios", nargs="*", default=None)
    args = parser.parse_args(argv)
    names = args.scenarios or coop_marl.list_scenarios()
    print("| scenario | arms | links | informed | final error [m] | mean μ | violations | elastic / failed | steps | wall [s] |")
    print("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|")
    for name in names:
        r = episode(name, args.seed)
        inf = r["informed"] if len(r["informed"]) <= 4 else f"{len(r['informed'])} arms"
        print(f"| {r['scenario']} | {r['arms']} | {r['links']} | {inf} | {r['final_error']:.2e} | {r['mean_mu']:.4f} | "
              f"{r['violations']} | {r['elastic']} / {r['failed']} | {r['steps']} | {r['wall']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
