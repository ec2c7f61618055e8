"""Agent-steps/s of this checkout against another one (a worktree of an older commit), measured
in alternation: each loop runs in a fresh process, rounds alternate the two trees, and the
medians over rounds are compared. This workplace's machines change speed by 2× between runs, so
only ratios taken this way (or instruction counts, ``scripts/step_instructions.py``) compare.

    git worktree add /tmp/base <commit>
    python scripts/speedup.py --base /tmp/base [--rounds 3] [--train-steps 200000] [--loops ...]

Loops (ring4): ``parallel_qp`` the ParallelEnv stepped with the ``qp`` policy; ``vector_residual``
and ``vector_scratch`` the package's vector env (8 copies, all in the measuring process) with zero
actions in residual mode and from scratch (through Π); ``vector_residual_workers`` the residual one
at the training's setting (each tree's hyper-parameter file's ``workers``, in that tree's meaning);
``train_residual`` and ``train_scratch`` PPO training through the vector env with ``coop-marl
train``'s settings for ring4 (the hyper-parameter file; the model its algorithm's ``build`` makes, as
that tree's ``coop-marl train`` does), the first rollout's setup left out.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
loop, steps, train_steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
import coop_marl
from coop_marl import policies

def rate(step, agents, calls, blocks=5):
    for _ in range(5):
        step()
    spent = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(calls):
            step()
        spent.append(time.perf_counter() - t0)
    return agents * calls / float(np.median(spent))

if loop == "parallel_qp":
    env = coop_marl.parallel_env("ring4", max_cycles=10**9)
    policy = policies.make("qp", env)
    state = {"obs": env.reset(seed=0)[0]}
    def step():
        state["obs"] = env.step(policy(state["obs"]))[0]
    out = rate(step, 4, steps // 4)
elif loop.startswith("vector_"):
    from coop_marl.learning.train import hyperparameters
    from coop_marl.learning.vector import vector_env
    _, hp = hyperparameters("residual_ppo", "ring4")
    workers = min(hp["workers"], 8) if loop.endswith("_workers") else 0  # the training's setting, or every copy here
    vec = vector_env("ring4", 8, loop.split("_")[1], seed=0, workers=workers)
    vec.reset()
    zeros = np.zeros((vec.num_envs, *vec.action_space.shape), dtype=np.float32)
    out = rate(lambda: vec.step(zeros), vec.num_envs, steps // vec.num_envs)
else:
    import torch
    from coop_marl.learning import algorithms
    from coop_marl.learning.train import default_learn_threads, hyperparameters, rollout_clock
    from coop_marl.learning.vector import vector_env
    algorithm, mode = ("residual_ppo", "residual") if loop == "train_residual" else ("ppo", "scratch")
    _, hp = hyperparameters(algorithm, "ring4")
    torch.set_num_threads(1)
    kw = {"scale": hp["scale"]} if mode == "residual" else {}
    vec = vector_env("ring4", hp["num_envs"], mode, seed=0, workers=min(hp["workers"], hp["num_envs"]), **kw)
    model = algorithms.get(algorithm).build(vec, hp, 0, "cpu")  # the tree's own model, as its coop-marl train builds it
    clock = rollout_clock(default_learn_threads())
    try:  # as coop-marl train (where the tree has it)
        from coop_marl.learning.train import unchecked_distributions
    except ImportError:
        from contextlib import nullcontext as unchecked_distributions
    with unchecked_distributions():
        model.learn(total_timesteps=train_steps, callback=clock)
    end = time.perf_counter()
    vec.close()
    out = model.num_timesteps / (end - clock.first_start)
print(json.dumps({"rate": out, "package": coop_marl.__file__}))
"""

LOOPS = ("parallel_qp", "vector_residual", "vector_scratch", "vector_residual_workers", "train_residual", "train_scratch")


def measure(tree: Path, loop: str, steps: int, train_steps: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    # run in the tree: ``python -c`` puts the working directory first on sys.path, before PYTHONPATH
    out = subprocess.run([sys.executable, "-c", CHILD, loop, str(steps), str(train_steps)], env=env, capture_output=True,
                         text=True, check=True, cwd=tree)
    if not out.stdout.strip():
        raise RuntimeError(out.stderr)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    if not got["package"].startswith(str(tree)):
        raise RuntimeError(f"the child imported {got['package']}, not the tree {tree}")
    return got["rate"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True, help="the other checkout (a git worktree)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=8000, help="agent-steps per timed block of the stepping loops")
    parser.add_argument("--train-steps", type=int, default=200_000, help="agent-steps of each training run")
    parser.add_argument("--loops", nargs="+", default=list(LOOPS), choices=LOOPS)
    parser.add_argument("--json", type=Path, default=None, help="also write the rates here")
    args = parser.parse_args()
    here = Path(__file__).resolve().parents[1]
    trees = {"base": args.base.resolve(), "this": here}
    rates: dict = {name: {loop: [] for loop in args.loops} for name in trees}
    for r in range(args.rounds):
        for loop in args.loops:
            for name, tree in (trees.items() if r % 2 == 0 else reversed(trees.items())):
                rates[name][loop].append(measure(tree, loop, args.steps, args.train_steps))
                print(f"round {r + 1} {loop:16s} {name}: {rates[name][loop][-1]:,.0f} agent-steps/s", flush=True)
    med = {name: {loop: statistics.median(v) for loop, v in by.items()} for name, by in rates.items()}
    print("\n| loop | base | this | this / base |\n|---|---:|---:|---:|")
    for loop in args.loops:
        print(f"| {loop} | {med['base'][loop]:,.0f} | {med['this'][loop]:,.0f} | {med['this'][loop] / med['base'][loop]:.2f} |")
    if "parallel_qp" in args.loops:
        for loop in args.loops[1:] if args.loops[0] == "parallel_qp" else args.loops:
            if loop != "parallel_qp":
                print(f"{loop} / parallel_qp: base {med['base'][loop] / med['base']['parallel_qp']:.2f}, "
                      f"this {med['this'][loop] / med['this']['parallel_qp']:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"rates": rates, "median": med}, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
