"""QP policy cost per agent-step, split into local view, terms, solve and overhead.

    python scripts/bench_qp.py [--steps 300] [--arms 100]

In one run: the bare native solve of the same QPs with the default backend (the floor), every
installed backend on those QPs, the QP policy per agent-step on ``ring4``, and the whole
control step of an N-arm line (default 100 arms, 3 m apart).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import coop_marl
from coop_marl import policies
from coop_marl.controller import DistributedQP
from coop_marl.solver import DEFAULT_SOLVER, QPProblem, available_solvers, solve


def _collect_views(env, steps):
    """Local views of every agent along a QP-controlled episode (static reference)."""
    pol = policies.make("qp", env)
    obs, _ = env.reset(seed=0)
    views = []
    for _ in range(steps):
        views.extend(env.local_view(a) for a in env.agents)
        obs, *_ = env.step(pol(obs))
    return views


def _problems(views):
    out = []
    for v in views:
        t = DistributedQP(v.gains).terms(v)
        G, h = (t.inequality.G, t.inequality.h) if len(t.inequality) else (None, None)
        out.append(QPProblem(t.objective.P, t.objective.q, t.equality.C, t.equality.d, G, h, t.box.lower, t.box.upper))
    return out


def _bare_daqp(problems):
    """Native daqp on prebuilt arrays: the floor of one solve [µs]."""
    import daqp

    packed = []
    for p in problems:
        n = len(p.q)
        A = p.A if p.G is None else np.vstack([p.A, p.G])
        bu = np.concatenate([p.ub, p.b] + ([] if p.G is None else [p.h]))
        bl = np.concatenate([p.lb, p.b] + ([] if p.G is None else [np.full(len(p.h), -1e30)]))
        sense = np.concatenate([np.zeros(n, np.int32), np.full(len(p.b), 5, np.int32), np.zeros(0 if p.G is None else len(p.h), np.int32)])
        packed.append((np.array(p.P), np.array(p.q), np.array(A), bu, bl, sense))
    t0 = time.perf_counter()
    for args in packed:
        daqp.solve(*args)
    return (time.perf_counter() - t0) / len(packed) * 1e6


def _median_per_call(fn, items):
    times = []
    for it in items:
        t0 = time.perf_counter()
        fn(it)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--arms", type=int, default=100)
    args = parser.parse_args(argv)

    env = coop_marl.parallel_env("ring4", reference="static", max_cycles=10**9)
    views = _collect_views(env, args.steps)
    problems = _problems(views)
    floor = _bare_daqp(problems)
    print(f"QPs from ring4 local views: {len(problems)}")
    print(f"bare native daqp solve (floor): {floor:8.1f} µs")
    print("backends through coop_marl.solver.solve (median µs per solve):")
    for name in available_solvers():
        sub = problems[: 200 if name in ("daqp", "quadprog") else 60]
        print(f"  {name:<10} {_median_per_call(lambda p: solve(p, name), sub):8.1f}")

    qp = DistributedQP(env.scenario.gains)
    t_terms = _median_per_call(qp.terms, views)
    t_command = _median_per_call(qp.command, views)
    env.reset(seed=0)
    t_view = _median_per_call(env.local_view, env.agents * 200)
    pol = policies.make("qp", env)
    obs, _ = env.reset(seed=0)
    calls = []
    for _ in range(args.steps):
        t0 = time.perf_counter()
        actions = pol(obs)
        calls.append(time.perf_counter() - t0)
        obs, *_ = env.step(actions)
    per_agent = float(np.median(calls)) / len(env.possible_agents) * 1e6
    print(f"ring4 per agent-step: local_view {t_view:.1f} µs, terms {t_terms:.1f} µs, "
          f"terms+solve (DistributedQP.command) {t_command:.1f} µs, whole policy {per_agent:.1f} µs")
    print(f"ratio whole policy / bare solve: {per_agent / floor:.2f}; command / bare solve: {t_command / floor:.2f}")

    big = coop_marl.parallel_env("ring4", num_arms=args.arms, topology="line", layout={"kind": "line", "spacing": 3.0},
                                 reference="static", max_cycles=10**9)
    pol = policies.make("qp", big)
    obs, _ = big.reset(seed=0)
    steps, env_steps = [], []
    for _ in range(30):
        t0 = time.perf_counter()
        actions = pol(obs)
        t1 = time.perf_counter()
        obs, *_ = big.step(actions)
        steps.append(t1 - t0)
        env_steps.append(time.perf_counter() - t1)
    ctrl, stp = float(np.median(steps)) * 1e3, float(np.median(env_steps)) * 1e3
    print(f"{args.arms}-arm line: QP control step {ctrl:.2f} ms ({ctrl * 1e3 / args.arms:.1f} µs per arm), "
          f"env step {stp:.2f} ms; links {big.topology.num_links} (all-to-all: {args.arms * (args.arms - 1) // 2})")


if __name__ == "__main__":
    main()
