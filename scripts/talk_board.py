"""Learning when to talk, measured: final error against messages per agent-step on the ideal
channel's ring4, star6 and grid9 and on the channel tier (docs/network.md, "The trade-off").

Points: sending every step (``qp_aware``), ``qp_event`` at each setting of its rule (the default
and the sweep of docs/network.md), and the learned gate (``gate_mappo``) at each message cost,
its k-th evaluation seed acting with training seed k's checkpoint (as the leaderboard pairs
them). Each point's interval is rliable's 95% stratified-bootstrap interval of the mean over its
runs (evaluation seeds; for the gate, its training seeds); the channel tier's aggregate is, per
run, the mean messages over the tier's scenarios and the geometric mean of the final error over
sending every step's (its geometric mean over the seeds) there. The Pareto front: the points no other point beats on both
means. Episodes are kept in ``OUT/episodes.jsonl`` (a rerun runs only what is missing).

    python scripts/talk_board.py --gates results/gate --out results/talk [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

#: (threshold [m], horizon [s]) of qp_event's sweep; the default (3e-5, 7) first
EVENT_SETTINGS = ((3e-5, 7.0), (2e-5, 10.0), (4e-5, 5.0), (5e-5, 3.0), (5e-5, 10.0), (1e-4, 10.0))
IDEAL = ("ring4", "star6", "grid9")
TIER = ("late6", "lossy6", "sparse6", "lossy64")
SEEDS = (0, 1, 2, 3, 4)


def episode(args) -> dict:
    """One episode of a point: its final error [mm] and messages per agent-step, as the board measures them."""
    point, scenario, seed, policy, options, checkpoint = args
    from coop_marl.benchmark.rollout import Job, run_episode

    r = run_episode(Job(policy, scenario, seed, checkpoint=checkpoint), options)
    return {"point": point, "scenario": scenario, "seed": seed, "failed": r.failed,
            "final_error_mm": r.metrics.get("final_error_mm"), "messages": r.metrics.get("messages")}


def points(gates: Path) -> dict[str, tuple[str, dict, list[str] | None]]:
    """Every point: its name → (policy, its options, its checkpoints by seed or None)."""
    out = {"every step": ("qp_aware", {}, None)}
    for th, hz in EVENT_SETTINGS:
        out[f"qp_event {th * 1e3:g} mm, {hz:g} s"] = ("qp_event", {"threshold": th, "horizon": hz}, None)
    for cost_dir in sorted((p for p in gates.glob("cost*") if p.is_dir()), key=lambda p: float(p.name[4:])):
        runs = sorted(cost_dir.glob("gate_mappo_*_s*"), key=lambda p: int(p.name.rsplit("_s", 1)[1]))
        configs = [json.loads((r / "config.json").read_text()) for r in runs if (r / "config.json").is_file()]
        finished = len(configs) == len(runs) and all(c["agent_steps"] >= c["hyperparams"]["total_steps"] for c in configs)
        if runs and finished and len(runs) >= len(SEEDS):  # (a campaign still training waits)
            out[f"gate, cost {float(cost_dir.name[4:]):g}"] = ("gate_mappo", {}, [str(r) for r in runs])
    return out


def interval(matrix: np.ndarray, func) -> tuple[float, float, float]:
    """(point estimate, 95% lower, upper) of ``func`` over a (runs, tasks) matrix: rliable's
    stratified bootstrap (runs resampled within each task)."""
    from rliable import library as rly

    if matrix.shape[0] < 2:
        v = float(func(matrix))
        return v, math.nan, math.nan
    np.random.seed(0)  # (rliable's bootstrap draws from numpy's global stream: the same intervals on every run)
    est, ci = rly.get_interval_estimates({"x": matrix}, lambda m: np.array([func(m)]), reps=2000)
    return float(est["x"][0]), float(ci["x"][0, 0]), float(ci["x"][1, 0])


def pareto(stats: dict[str, dict]) -> list[str]:
    """The points no other point beats on both mean messages and mean final error."""
    names = list(stats)
    front = []
    for a in names:
        ma, ea = stats[a]["messages"][0], stats[a]["final_error"][0]
        if not any(stats[b]["messages"][0] <= ma and stats[b]["final_error"][0] <= ea
                   and (stats[b]["messages"][0], stats[b]["final_error"][0]) != (ma, ea) for b in names if b != a):
            front.append(a)
    return sorted(front, key=lambda n: stats[n]["messages"][0])


def dominates(a: dict, b: dict) -> dict:
    """Whether point ``a`` dominates ``b``: in the means, and with the intervals (a's upper bound of
    messages below b's lower, a's lower bound of the final error not above b's upper)."""
    means = a["messages"][0] < b["messages"][0] and a["final_error"][0] <= b["final_error"][0]
    separated = a["messages"][2] < b["messages"][1] and a["final_error"][1] <= b["final_error"][2]
    return {"means": bool(means), "intervals": bool(means and separated)}


def plot(title: str, stats: dict[str, dict], front: list[str], path: Path, xlabel: str, ylabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    seen: set[str] = set()
    for name, st in stats.items():
        (mx, mlo, mhi), (ex, elo, ehi) = st["messages"], st["final_error"]
        kind = "s" if name == "every step" else ("o" if name.startswith("qp_event") else "^")
        color = "black" if name == "every step" else ("tab:blue" if name.startswith("qp_event") else "tab:red")
        xerr = None if math.isnan(mlo) else [[mx - mlo], [mhi - mx]]
        yerr = None if math.isnan(elo) else [[ex - elo], [ehi - ex]]
        group = "every step" if name == "every step" else ("qp_event's settings" if name.startswith("qp_event") else "learned gate")
        ax.errorbar(mx, ex, xerr=xerr, yerr=yerr, fmt=kind, color=color, ms=6, capsize=2,
                    label=group if group not in seen else None)
        seen.add(group)
        ax.annotate(name.replace("qp_event ", "").replace("gate, ", ""), (mx, ex), fontsize=6, xytext=(3, 3), textcoords="offset points")
    fx = [stats[n]["messages"][0] for n in front]
    fy = [stats[n]["final_error"][0] for n in front]
    ax.plot(fx, fy, "--", color="grey", lw=1, label="Pareto front")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gates", type=Path, default=Path("results/gate"), help="the campaign's folder: cost<C>/gate_mappo_*_s<k>/")
    parser.add_argument("--out", type=Path, default=Path("results/talk"))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "episodes.jsonl"
    done = {}
    if log.is_file():
        for line in log.read_text().splitlines():
            r = json.loads(line)
            done[(r["point"], r["scenario"], r["seed"])] = r
    pts = points(args.gates)
    jobs = []
    for name, (policy, options, ckpts) in pts.items():
        for sc in IDEAL + TIER:
            for k in SEEDS:
                if (name, sc, k) not in done:
                    jobs.append((name, sc, k, policy, options, None if ckpts is None else ckpts[k % len(ckpts)]))
    with ProcessPoolExecutor(args.workers) as pool, log.open("a") as f:
        for r in pool.map(episode, jobs):
            done[(r["point"], r["scenario"], r["seed"])] = r
            f.write(json.dumps(r) + "\n")
            f.flush()
    failed = [r for r in done.values() if r["failed"]]
    if failed:
        raise SystemExit(f"{len(failed)} episodes failed, e.g. {failed[0]}")

    def matrix(name, scenarios, key):
        return np.array([[done[(name, sc, k)][key] for sc in scenarios] for k in SEEDS], dtype=float)

    report = {"seeds": list(SEEDS), "points": {n: {"policy": p, "options": o, "checkpoints": c} for n, (p, o, c) in pts.items()},
              "scenarios": {}, "tier": {}}
    lines = ["# Learning when to talk: the trade-off", "",
             "Final error [mm] against messages per agent-step; means over seeds 0-4 with rliable's 95% "
             "stratified-bootstrap intervals (the gate: its 5 training seeds). **Bold**: on the Pareto front. "
             "Made by `python scripts/talk_board.py`.", ""]
    default = f"qp_event {EVENT_SETTINGS[0][0] * 1e3:g} mm, {EVENT_SETTINGS[0][1]:g} s"

    def table(stats, front, ref_name, err_label):
        out = [f"| point | messages / agent-step | {err_label} | dominates qp_event's default (means; intervals) |",
               "|---|---|---|---|"]
        for n, st in stats.items():
            d = dominates(st, stats[default]) if n != default else None
            mark = "" if d is None else ("yes; yes" if d["intervals"] else ("yes; no" if d["means"] else "no"))
            m, e = st["messages"], st["final_error"]
            name = f"**{n}**" if n in front else n
            out.append(f"| {name} | {m[0]:.3f} [{m[1]:.3f}, {m[2]:.3f}] | {e[0]:.4g} [{e[1]:.4g}, {e[2]:.4g}] | {mark} |")
        return out

    for sc in IDEAL + TIER:
        stats = {n: {"messages": interval(matrix(n, [sc], "messages"), np.mean),
                     "final_error": interval(matrix(n, [sc], "final_error_mm"), np.mean)} for n in pts}
        front = pareto(stats)
        report["scenarios"][sc] = {"stats": stats, "pareto": front}
        plot(f"{sc}: final error against messages (95% intervals)", stats, front, args.out / f"{sc}.png",
             "messages per agent-step", "final error [mm]")
        lines += [f"## {sc}", "", f"![{sc}]({sc}.png)", "", *table(stats, front, default, "final error [mm]"), ""]
    every = {sc: float(np.exp(np.mean(np.log(matrix("every step", [sc], "final_error_mm"))))) for sc in TIER}
    ref = np.array([every[sc] for sc in TIER])
    stats = {n: {"messages": interval(matrix(n, TIER, "messages"), np.mean),
                 "final_error": interval(matrix(n, TIER, "final_error_mm") / ref, lambda m: float(np.exp(np.mean(np.log(m)))))}
             for n in pts}
    front = pareto(stats)
    report["tier"] = {"scenarios": list(TIER), "stats": stats, "pareto": front}
    plot("the channel tier: geometric mean final error over every step's", stats, front, args.out / "channel-tier.png",
         "messages per agent-step (mean over the tier)", "final error / every step's (geometric mean)")
    lines += [f"## The channel tier ({', '.join(TIER)})", "", "![the channel tier](channel-tier.png)", "",
              *table(stats, front, default, "final error / every step's, geometric mean"), ""]
    grid = report["scenarios"]["grid9"]["stats"]
    reach = [n for n, st in grid.items() if n.startswith("gate") and st["messages"][0] <= 0.3 * grid["every step"]["messages"][0]
             and st["final_error"][0] <= 2 * grid["every step"]["final_error"][0]]
    report["grid9_30pct_at_2x"] = reach
    lines += ["## grid9: ≤ 30% of the messages at ≤ 2× the final error of sending every step", "",
              (", ".join(reach) if reach else "no learned point") + " (means).", ""]
    (args.out / "results.json").write_text(json.dumps(report, indent=1))
    (args.out / "index.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
