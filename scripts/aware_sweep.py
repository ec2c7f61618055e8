"""qp_aware under constant delay and on the channel family's test split, beside qp_observer.

    python scripts/aware_sweep.py grid --jobs 2 > grid.md      # graphs of 4-8 arms, circle and figure-8, delays 0-10
    python scripts/aware_sweep.py channel --jobs 2 > channel.md  # every channel:test draw, seed 0

``grid``: every graph of 4, 6 and 8 arms (ring, line, star, ring with a chord, random p = 0.5),
arm 0 the one informed, a circle or figure-eight of radius 0.1 m and period 15, 25 or 40 s,
every message 0, 5 or 10 steps late; 1,500 steps (30 s), final error (mean over the arms at the
last step, the board's) of qp_aware and qp_observer, seed 0. ``channel``: the board's final
error of both on each test draw. Both print Markdown tables and the worst cases.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from coop_marl import parallel_env, policies
from coop_marl.task.scenario import load_scenario, split_names

TOPOLOGIES = ("ring", "line", "star", "chord", "random")


def graph(kind: str, n: int) -> dict:
    if kind == "chord":
        return {"kind": "edges", "edges": [[i, (i + 1) % n] for i in range(n)] + [[0, n // 2]]}
    if kind == "random":
        return {"kind": "random", "p": 0.5, "seed": n}
    if kind == "star":
        return {"kind": "star", "hub": n - 1}  # arm 0, the informed one, a leaf: two hops to the others
    return {"kind": kind}


def final_error(scenario, policy: str, steps: int | None = None, **kwargs) -> float:
    env = parallel_env(scenario, **({} if steps is None else {"max_cycles": steps}))
    pol = policies.make(policy, env, **kwargs)
    obs, _ = env.reset(seed=0)
    pol.reset(0)
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
    env.close()
    return 1e3 * float(np.mean([i["tracking_error"] for i in infos.values()]))


def grid_case(case: tuple) -> tuple:
    n, topo, kind, period, delay = case
    s = load_scenario("ring4").with_overrides(
        name=f"{topo}{n}", num_arms=n, layout={"kind": "circle", "radius": 0.33 * n}, topology=graph(topo, n),
        reference={"kind": kind, "radius": 0.1, "period": period, "height": 0.6}, channel={"delay": delay}, informed=[0])
    aware = final_error(s, "qp_aware", 1500)
    always = final_error(s, "qp_aware", 1500, relay="always") if delay == 0 else aware  # the same policy where messages are late
    return case, aware, final_error(s, "qp_observer", 1500), always


def channel_case(name: str) -> tuple:
    aware = final_error(name, "qp_aware")
    return name, aware, final_error(name, "qp_observer"), aware


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["grid", "channel"])
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--delays", type=int, nargs="+", default=[0, 1, 5, 10], help="message delays [steps] of the grid")
    args = parser.parse_args()
    if args.what == "grid":
        cases = list(itertools.product((4, 6, 8), TOPOLOGIES, ("circle", "figure8"), (15.0, 25.0, 40.0), args.delays))
        fn = grid_case
    else:
        cases, fn = split_names("channel:test"), channel_case
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(fn, cases))
    print("| case | qp_aware final [mm] | qp_observer final [mm] | qp_aware, relay='always' [mm] |\n|---|---:|---:|---:|")
    for case, aware, blind, always in rows:
        print(f"| {case} | {aware:.4g} | {blind:.4g} | {always:.4g} |")
    delays = sorted({r[0][-1] for r in rows}) if args.what == "grid" else [None]
    for d in delays:
        mine = [r for r in rows if d is None or r[0][-1] == d]
        aware, blind, always = (np.array([r[k] for r in mine]) for k in (1, 2, 3))
        worst = mine[int(np.argmax(aware))]
        print(f"\n{'all' if d is None else f'delay {d}:'} {len(mine)} cases: qp_aware's final error at most {aware.max():.4g} mm "
              f"({worst[0]}), median {np.median(aware):.3g}; qp_observer's at most {blind.max():.4g}, median {np.median(blind):.3g}; "
              f"qp_aware worse than qp_observer on {int((aware > blind).sum())}; relay='always' at most {always.max():.4g}",
              file=sys.stdout)


if __name__ == "__main__":
    main()
