"""The network figures of ``docs/network.md`` and the challenge scenarios' comments: the
channel-aware reference against the ideal-channel one, event-triggered sending against sending
every step, and each challenge scenario against the same file with its difficulty removed.

    python scripts/network_figures.py [--seeds 3] [--workers 2] > figures.md
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import coop_marl
from coop_marl import policies
from coop_marl.task.scenario import list_scenarios, load_scenario

#: (threshold [m], horizon [s]) of the event-triggered rule swept; the default is (3e-5, 7)
EVENT_SETTINGS = ((2e-5, 10.0), (3e-5, 7.0), (4e-5, 5.0), (5e-5, 3.0), (5e-5, 10.0), (1e-4, 10.0))


def episode(args) -> tuple[float, float, float, float]:
    """(mean error [mm], final error [mm], messages per agent-step, elastic share) of one episode."""
    scenario, policy, seed, kwargs = args
    env = coop_marl.CoopArmsEnv(scenario)
    pol = policies.make(policy, env, **kwargs)
    obs, _ = env.reset(seed=seed)
    pol.reset(seed)
    errors, messages, elastic, steps = [], 0, 0, 0
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
        errors.append(np.mean([i["tracking_error"] for i in infos.values()]))
        messages += sum(i["messages_sent"] for i in infos.values())
        elastic += sum(i.get("qp_status") == 1 for i in infos.values())
        steps += len(infos)
    final = np.mean([infos[a]["tracking_error"] for a in infos])
    env.close()
    return 1e3 * float(np.mean(errors)), 1e3 * float(final), messages / steps, elastic / steps


def easier(scenario):
    """The same file with its difficulty removed: the ideal channel (and no channel, delay or noise
    event) for a channel scenario, no obstacles for an obstacle one."""
    if "obstacles" in scenario.tags:
        return scenario.with_overrides(obstacles=[])
    keep = [dataclasses.asdict(e) for e in scenario.events if e.kind not in ("delay", "noise", "channel")]
    for e in keep:
        if e.get("channel") is None:
            e.pop("channel", None)
    return scenario.with_overrides(channel={}, events=keep)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", default="goals,bundled,event,challenge")
    args = parser.parse_args()
    seeds = range(args.seeds)
    parts = args.only.split(",")
    pool = ProcessPoolExecutor(args.workers)

    def measure(jobs: dict, jobs_kw: dict | None = None) -> dict:
        """Every job (scenario, policy) over the seeds, with its policy kwargs from ``jobs_kw``."""
        jobs_kw = jobs_kw or {}
        keys = list(jobs)
        flat = [(k, s) for k in keys for s in seeds]
        out = list(pool.map(episode, [(*jobs[k], s, jobs_kw.get(k, {})) for k, s in flat]))
        return {k: np.mean([out[i] for i, (kk, _) in enumerate(flat) if kk == k], axis=0) for k in keys}

    def fmt(x):
        return f"{x:.3g}"

    print(f"Means over seeds {list(seeds)}; errors in mm.\n")
    if "goals" in parts:
        ring4 = load_scenario("ring4")
        conditions = {"ideal": {}, "5 steps late": {"delay": 5}, "15 steps late": {"delay": 15}, "30% loss": {"loss": 0.3}}
        pols = ("qp", "qp_central", "qp_observer", "qp_aware")
        jobs = {(c, p): (ring4.with_overrides(channel=ch), p) for (c, ch), p in itertools.product(conditions.items(), pols)}
        res = measure(jobs)
        print("## ring4 under the channel (final error)\n")
        print("| channel | " + " | ".join(pols) + " |\n|---|" + "---:|" * len(pols))
        for c in conditions:
            print(f"| {c} | " + " | ".join(fmt(res[(c, p)][1]) for p in pols) + " |")
        print()
    if "bundled" in parts:
        names = [n for n in list_scenarios() if "challenge" not in load_scenario(n).tags and "large" not in load_scenario(n).tags]
        jobs = {(n, p): (load_scenario(n), p) for n in names for p in ("qp_observer", "qp_aware")}
        res = measure(jobs)
        print("## qp_aware against qp_observer on the bundled scenarios\n")
        print("| scenario | channel | qp_observer final | qp_aware final | qp_observer mean | qp_aware mean |\n|---|---|---:|---:|---:|---:|")
        for n in names:
            o, a = res[(n, "qp_observer")], res[(n, "qp_aware")]
            events = [e for e in load_scenario(n).events if e.kind in ("delay", "noise", "channel")]
            print(f"| {n} | {'events: ' + ', '.join(e.describe() for e in events) if events else 'ideal'} | {fmt(o[1])} | {fmt(a[1])} | {fmt(o[0])} | {fmt(a[0])} |")
        print()
    if "event" in parts:
        jobs, jobs_kw = {}, {}
        for n in ("ring4", "star6", "grid9"):
            jobs[(n, "every")] = (load_scenario(n), "qp_aware")
            for th, hz in EVENT_SETTINGS:
                jobs[(n, th, hz)] = (load_scenario(n), "qp_event")
                jobs_kw[(n, th, hz)] = {"threshold": th, "horizon": hz}
        res = measure(jobs, jobs_kw)
        print("## Event-triggered sending (qp_event) against sending every step (qp_aware)\n")
        print("| scenario | threshold [mm] | horizon [s] | messages / agent-step | final error | × every step's | mean error |\n"
              "|---|---:|---:|---:|---:|---:|---:|")
        for n in ("ring4", "star6", "grid9"):
            e = res[(n, "every")]
            print(f"| {n} | every step | | {e[2]:.3f} | {fmt(e[1])} | 1 | {fmt(e[0])} |")
            for th, hz in EVENT_SETTINGS:
                r = res[(n, th, hz)]
                print(f"| {n} | {th * 1e3:g} | {hz:g} | {r[2]:.3f} | {fmt(r[1])} | {r[1] / e[1]:.2f} | {fmt(r[0])} |")
        print()
    if "challenge" in parts:
        names = list_scenarios("challenge")
        pols = ("qp", "qp_observer", "qp_aware", "qp_event")
        jobs = {}
        for n in names:
            s = load_scenario(n)
            for p in pols:
                jobs[(n, "hard", p)] = (s, p)
            jobs[(n, "easy", "qp_observer")] = (easier(s), "qp_observer")
        res = measure(jobs)
        print("## The challenge tier (mean error; final error in brackets)\n")
        print("| scenario | qp_observer, difficulty removed | " + " | ".join(pols)
              + " | qp_observer ratio | gap qp_aware recovers | qp_observer elastic |\n|---|---:|" + "---:|" * (len(pols) + 3))
        for n in names:
            easy = res[(n, "easy", "qp_observer")]
            hard = {p: res[(n, "hard", p)] for p in pols}
            o, a = hard["qp_observer"], hard["qp_aware"]
            gap = (o[0] - a[0]) / (o[0] - easy[0])
            print(f"| {n} | {fmt(easy[0])} ({fmt(easy[1])}) | " + " | ".join(f"{fmt(hard[p][0])} ({fmt(hard[p][1])})" for p in pols)
                  + f" | {o[0] / easy[0]:.1f} | {gap:.0%} | {o[3]:.1%} |")
        print()
    pool.shutdown()


if __name__ == "__main__":
    main()
