"""``coop-marl bench``: speed and scaling against their floors, measured in one run.

    coop-marl bench --out bench/            # the full run (a few minutes)
    coop-marl bench --quick --out /tmp/b    # a smoke run (seconds)

Writes ``bench.md``, ``bench.json`` and ``scaling.png``. Floors are the bare PyBullet calls
a PyBullet-based env needs for the same work — per arm ``resetJointStatesMultiDof`` (or
motors + ``stepSimulation`` × sub-steps), ``getJointStates``, ``getLinkStates`` (FK) and
``calculateJacobian``, plus the ``getClosestPoints`` calls of the pairs within the influence
distance — and the bare native daqp solve of the same QPs. Wall-clock figures are medians of
several batches, except the training table's loop rates: whole loops by wall clock, timed in
alternating blocks (:func:`interleaved_rates`). Ratios are taken within the run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import time
from pathlib import Path

import numpy as np

from .. import policies
from ..argtypes import output_folder
from ..control.controller import DistributedQP
from ..control.native import quadprog as _quadprog
from ..control.solver import QPProblem, available_solvers, solve
from ..env import parallel_env
from ..sim.kernels import numba as _numba
from ..sim.world import DEFAULT_ARMS_PER_WORLD

__all__ = ["main", "run_bench"]


def _median_rate(fn, calls: int, batches: int = 5) -> float:
    """Median seconds per call over ``batches`` batches of ``calls`` calls."""
    out = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        out.append((time.perf_counter() - t0) / calls)
    return float(np.median(out))


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _line_env(n: int, physics: str, **kw):
    return parallel_env("ring4", num_arms=n, topology="line" if n > 1 else "ring", layout={"kind": "line", "spacing": 3.0},
                                  physics=physics, reference="static", max_cycles=10**9, informed=[0], **kw)


def _actions(env, rng, count=32):
    v = env.robot.velocity_array
    return [{a: rng.uniform(-v, v) for a in env.possible_agents} for _ in range(count)]


def floor_step(env) -> float:
    """Seconds of the bare PyBullet calls of one env step (see the module docstring)."""
    w = env.world
    c, joints = w.bullet, w.joint_indices
    dynamic = env.scenario.physics == "dynamic"
    # dynamic mode: the calls go to the clients that step the arms (one, or one per group); each
    # client's calls bound once, as the world binds them (BulletClient builds a partial per access)
    clients = [(p.client, p.arm_ids, p.arms) for p in w.clients.worlds] if dynamic else [(c, w.arm_ids, list(range(w.num_arms)))]
    worlds = [(cl.setJointMotorControlArray, cl.resetJointStatesMultiDof, cl.stepSimulation, cl.getJointStates, cl.getLinkStates,
               cl.calculateJacobian, bodies, index) for cl, bodies, index in clients]
    velocity = c.VELOCITY_CONTROL
    targets = [[[v] for v in row] for row in w.q.tolist()]
    zeros = [0.0] * len(joints)
    tool = w.tool_link
    snap = env.system.snapshot
    pairs = sorted({(int(i), o) for i, o in zip(snap.proximity.arm, snap.proximity.other)})
    queries = []  # each pair asked of the client that holds both (as World.proximity asks)
    for i, other in pairs:
        (wi, bi), (kind, _, j) = w.clients.home[i], other.partition("_")
        if kind == "obstacle":
            queries.append((w.clients.worlds[wi].closest, bi, w.clients.worlds[wi].obstacle_ids[int(j)]))
        elif w.clients.home[int(j)][0] == wi:
            queries.append((w.clients.worlds[wi].closest, bi, w.clients.home[int(j)][1]))
        else:
            w.sync([i, int(j)])
            queries.append((w.bullet.getClosestPoints, w.arm_ids[i], w.arm_ids[int(j)]))
    g = env.scenario.gains.d_influence
    sub = env.scenario.dynamics.substeps
    forces = list(env.robot.force_limits)

    def one():
        for motors, reset, _, _, _, _, bodies, index in worlds:
            for arm, i in zip(bodies, index):
                if dynamic:
                    motors(arm, joints, velocity, targetVelocities=zeros, forces=forces)
                else:
                    reset(arm, joints, targets[i])
        if dynamic:
            for _ in range(sub):
                for world in worlds:
                    world[2]()
        for _, _, _, get_j, get_l, jac, bodies, index in worlds:
            for arm, i in zip(bodies, index):
                get_j(arm, joints)
                get_l(arm, joints, computeForwardKinematics=1)
                jac(arm, tool, [0.0, 0.0, 0.0], [x[0] for x in targets[i]], zeros, zeros)
        for closest, a, b in queries:
            closest(a, b, g)

    return _median_rate(one, 50)


def pybullet_time(env, steps: int) -> tuple[float, float]:
    """(seconds per env step spent inside PyBullet itself — stepping, motors, joint reads and
    resets, closest points —, seconds per whole step) while stepping ``env`` under random
    actions, both from the same steps: the first is the part no change of ours can remove."""
    w = env.world
    calls = [(w, "_reset_joints"), (w, "_closest")]
    calls += [(p, name) for p in w.clients.worlds for name in ("step", "motors", "get_joints", "reset_joints", "closest")]
    spent, originals = [0.0], [(obj, name, getattr(obj, name)) for obj, name in calls]
    for obj, name, f in originals:

        def timed(*args, _f=f, **kwargs):
            t0 = time.perf_counter()
            try:
                return _f(*args, **kwargs)
            finally:
                spent[0] += time.perf_counter() - t0

        setattr(obj, name, timed)
    try:
        rng = np.random.default_rng(0)
        pool = _actions(env, rng)
        env.reset(seed=0)
        spent[0] = 0.0
        t0 = time.perf_counter()
        for k in range(steps):
            env.step(pool[k % len(pool)])
        whole = time.perf_counter() - t0
    finally:
        for obj, name, f in originals:
            setattr(obj, name, f)
    return spent[0] / steps, whole / steps


def env_rate(env, steps: int, policy=None) -> tuple[float, float]:
    """(seconds per env step, seconds per policy call) under random actions or ``policy``."""
    rng = np.random.default_rng(0)
    pool = _actions(env, rng)
    obs, _ = env.reset(seed=0)
    if policy is not None:
        policy.reset(0)
    step_t, pol_t = [], []
    for k in range(steps):
        t0 = time.perf_counter()
        actions = policy(obs) if policy is not None else pool[k % len(pool)]
        t1 = time.perf_counter()
        obs, *_ = env.step(actions)
        step_t.append(time.perf_counter() - t1)
        pol_t.append(t1 - t0)
    return float(np.median(step_t)), float(np.median(pol_t))


def qp_split(env, steps: int) -> dict[str, float]:
    """QP per agent-step [s] on the states of a ``qp`` episode: the command of the compiled pass
    (the policy's call for every arm of a step, its annotations included, over the arms), the
    per-arm reference path split into local view, terms, solve and the rest, and the bare
    native daqp call (``daqp.solve`` of the binding) on the same QPs; then the solver options on
    those QPs (:func:`solver_options`)."""
    import daqp

    pol = policies.make("qp", env)
    obs, _ = env.reset(seed=0)
    views, passes = [], []
    for _ in range(steps):
        views += [env.local_view(a) for a in env.agents]
        t0 = time.perf_counter()
        actions = pol(obs)
        passes.append((time.perf_counter() - t0) / len(env.agents))
        obs, *_ = env.step(actions)
    qp = DistributedQP(env.scenario.gains)
    t_view = _median_rate(lambda: env.system.build_view(0, env.possible_agents, False), 500)  # uncached build
    terms, solves, commands, bare, problems = [], [], [], [], []
    for v in views:
        t0 = time.perf_counter()
        t = qp.stacked(v)
        terms.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _, report = qp.command(v)
        commands.append(time.perf_counter() - t0)
        solves.append(report.solve_time)
        G = t.inequality.G if len(t.inequality) else np.zeros((0, len(v.q)))
        A = np.ascontiguousarray(np.vstack([t.equality.C, G]))
        n_eq, n_in = len(t.equality.d), len(G)
        bu = np.concatenate([t.box.upper, t.equality.d, t.inequality.h])
        bl = np.concatenate([t.box.lower, t.equality.d, np.full(n_in, -1e30)])
        sense = np.concatenate([np.zeros(len(v.q), np.int32), np.full(n_eq, 5, np.int32), np.zeros(n_in, np.int32)])
        P, q = np.eye(len(v.q)), np.array(t.objective.q)
        t0 = time.perf_counter()
        daqp.solve(P, q, A, bu, bl, sense)
        bare.append(time.perf_counter() - t0)
        problems.append((P, q, A, bu, bl, sense, t))
    med = lambda x: float(np.median(x))
    return {"backends": solver_options(problems), "compiled_command": med(passes), "local_view": t_view, "terms": med(terms),
            "solve": med(solves), "command": med(commands), "overhead": med(commands) - med(terms) - med(solves), "bare_solve": med(bare),
            "batched": pol.batch is not None}


def solver_options(problems: list) -> dict[str, float]:
    """Median µs-scale seconds per solve of the same QPs by each option the compiled pass could
    call: daqp's C solver from a compiled loop (what :mod:`coop_marl.control.batch` calls), the
    backends through :func:`~coop_marl.control.solver.solve`, OSQP natively with a kept
    warm-started solver, and ProxSuite's dense batch solve (``BatchQP`` + ``solve_in_parallel``,
    one and two threads; its set-up per QP apart)."""
    from ..control import native

    out: dict[str, float] = {}
    if native.NATIVE is not None:
        out["daqp (C, from compiled code)"] = _compiled_daqp(problems)
    for name in available_solvers():
        sample = problems[:: max(1, len(problems) // (200 if name in ("daqp", "quadprog") else 40))]
        times = []
        for *_, t in sample:
            G, h = (t.inequality.G, t.inequality.h) if len(t.inequality) else (None, None)
            times.append(solve(QPProblem(t.objective.P, t.objective.q, t.equality.C, t.equality.d, G, h, t.box.lower, t.box.upper),
                               name).solve_time)
        out[name] = float(np.median(times))
    if "osqp" in out:  # the native path: one kept solver, warm-started along one arm's consecutive QPs
        workspace, times, last = {}, [], None
        for *_, t in problems[:400:4]:
            G, h = (t.inequality.G, t.inequality.h) if len(t.inequality) else (None, None)
            sol = solve(QPProblem(t.objective.P, t.objective.q, t.equality.C, t.equality.d, G, h, t.box.lower, t.box.upper),
                        "osqp", last, workspace)
            last = sol.x
            times.append(sol.solve_time)
        out["osqp (native, warm)"] = float(np.median(times[5:]))
    out.update(_proxsuite_batch(problems))
    return out


def _compiled_daqp(problems: list, repeats: int = 20) -> float:
    """Seconds per solve of daqp_quadprog called from a compiled loop over the QPs."""
    from ..control import native

    if _solve_all is None:  # pragma: no cover - native.NATIVE needs numba
        return float("nan")
    lib = native.NATIVE
    fixed = [p for p in problems if len(p[3]) == len(problems[0][3])][:256]  # one shape: stacked
    H = np.ascontiguousarray(np.stack([p[0] for p in fixed]))
    f, A = np.stack([p[1] for p in fixed]), np.ascontiguousarray(np.stack([p[2] for p in fixed]))
    bu, bl, sense = np.stack([p[3] for p in fixed]), np.stack([p[4] for p in fixed]), np.stack([p[5] for p in fixed])
    _solve_all(lib.address, lib.settings, H, f, A, bu, bl, sense, 1)
    return _median_rate(lambda: _solve_all(lib.address, lib.settings, H, f, A, bu, bl, sense, repeats), 1) / (repeats * len(fixed))


def _solve_all_loop(address, settings, H, f, A, upper, lower, sense, repeats):
    n = f.shape[1]
    x, lam = np.empty(n), np.empty(upper.shape[1])
    problem, result = np.zeros(10, dtype=np.int64), np.zeros(8, dtype=np.int64)
    flags = 0
    for _ in range(repeats):
        for k in range(f.shape[0]):
            flags += _quadprog(address, settings, H[k], f[k], A[k], A.shape[1], upper[k], lower[k], sense[k], x, lam, problem, result)
    return flags


_solve_all = _numba.njit(cache=True)(_solve_all_loop) if _numba is not None and _quadprog is not None else None


def _proxsuite_batch(problems: list) -> dict[str, float]:
    """ProxSuite's dense batch solve of the QPs (the box as rows: ``BatchQP`` has no box form)."""
    try:
        from proxsuite import proxqp
    except ImportError:
        return {}
    batch = problems[:240]
    n = len(batch[0][1])
    rows = max(len(t.inequality) for *_, t in batch)

    def build():
        qps = proxqp.dense.BatchQP()
        for *_, t in batch:
            qp = qps.init_qp_in_place(n, len(t.equality.d), n + rows)
            qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = 1e-9, 0.0, False
            G, lo, up = np.zeros((n + rows, n)), np.full(n + rows, -1e20), np.full(n + rows, 1e20)
            G[:n], lo[:n], up[:n] = np.eye(n), t.box.lower, t.box.upper
            k = len(t.inequality)
            if k:
                G[n : n + k], up[n : n + k] = t.inequality.G, t.inequality.h
            qp.init(np.eye(n), np.asarray(t.objective.q), t.equality.C, t.equality.d, G, lo, up)
        return qps

    out = {}
    t0 = time.perf_counter()
    qps = build()
    out["proxsuite BatchQP set-up"] = (time.perf_counter() - t0) / len(batch)
    for threads in (1, 2):
        qps = build()
        t0 = time.perf_counter()
        proxqp.dense.solve_in_parallel(num_threads=threads, qps=qps)
        out[f"proxsuite BatchQP solve_in_parallel ({threads} thread{'s' if threads > 1 else ''})"] = (time.perf_counter() - t0) / len(batch)
    return out


def observer_cost(steps: int, rounds: int = 5) -> dict[str, float]:
    """Controller time per agent-step [s] of ``qp`` and ``qp_observer`` on ring4, measured in
    alternating rounds (so that a slow spell of the machine hits both)."""
    times: dict[str, list[float]] = {"qp": [], "qp_observer": []}
    for _ in range(rounds):
        for name in times:
            env = parallel_env("ring4", max_cycles=10**9)
            _, t = env_rate(env, steps, policies.make(name, env))
            times[name].append(t / len(env.possible_agents))
            env.close()
    out = {name: float(np.median(v)) for name, v in times.items()}
    out["ratio"] = out["qp_observer"] / out["qp"]
    return out


def interleaved_rates(loops: dict[str, tuple], blocks: int = 10, clock=time.perf_counter) -> dict[str, float]:
    """Agent-steps/s of each loop by wall clock, the loops timed in alternating blocks (so a
    drift of the machine's speed during the run falls on all of them alike). ``loops``: name →
    (a callable making one step of the loop, the agent-steps one call makes, calls per block)."""
    spent = dict.fromkeys(loops, 0.0)
    for _ in range(blocks):
        for name, (step, _, calls) in loops.items():
            t0 = clock()
            for _ in range(calls):
                step()
            spent[name] += clock() - t0
    return {name: agents * calls * blocks / spent[name] for name, (_, agents, calls) in loops.items()}


def _qp_reference():
    """ring4 under the ``qp`` policy, and one step of it (observation → policy → step): the
    reference loop of the training rows."""
    env = parallel_env("ring4", max_cycles=10**9)
    policy = policies.make("qp", env)
    state = {"obs": env.reset(seed=0)[0]}
    policy.reset(0)

    def step():
        state["obs"] = env.step(policy(state["obs"]))[0]

    return env, step


def engine_rates(steps: int) -> dict[str, dict[str, float]]:
    """One ParallelEnv + ``qp`` against the vector env in residual mode with zero actions on ring4,
    its copies as one system at 16 and 64 copies and each its own env at 16, in alternating blocks
    (:func:`interleaved_rates`): agent-steps/s and the ratio to the ParallelEnv's
    (``scripts/engine_rates.py``)."""
    from ..learning.vector import vector_env

    env, reference = _qp_reference()
    blocks = 10
    loops = {"parallel_qp": (reference, 4, max(1, steps // (4 * blocks)))}
    vecs = {f"{engine}_{k}": vector_env("ring4", k, "residual", seed=0, engine=engine, max_cycles=10**9)
            for engine, k in (("system", 16), ("system", 64), ("copies", 16))}
    for name, vec in vecs.items():
        vec.reset()
        zeros = np.zeros((vec.num_envs, *vec.action_space.shape), dtype=np.float32)
        loops[name] = (lambda vec=vec, zeros=zeros: vec.step(zeros), vec.num_envs, max(1, steps // (blocks * vec.num_envs)))
    for step, _, _ in loops.values():  # warm up
        for _ in range(5):
            step()
    rates = interleaved_rates(loops, blocks)
    env.close()
    for vec in vecs.values():
        vec.close()
    return {name: {"agent_steps_per_s": r, "over_parallel_qp": r / rates["parallel_qp"]} for name, r in rates.items()}


def board_rates(seeds: int, max_cycles: int, rounds: int = 3) -> dict[str, float]:
    """The board's episodes of ``qp_observer`` on ring4 over ``seeds`` evaluation seeds, one at a
    time (:func:`~coop_marl.benchmark.rollout.run_episode`) and as copies of one system
    (:func:`~coop_marl.benchmark.copies.run_seeds`), in alternating rounds: episodes/s of each
    (the median round) and their ratio (``scripts/board_rates.py``)."""
    from .copies import run_seeds
    from .rollout import Job, run_episode

    jobs = [Job("qp_observer", "ring4", k, max_cycles=max_cycles) for k in range(seeds)]
    run_seeds(jobs[:2]), run_episode(jobs[0])  # warm up (the compiled passes)
    one, together = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for j in jobs:
            run_episode(j)
        one.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        run_seeds(jobs)
        together.append(time.perf_counter() - t0)
    a, b = float(np.median(one)), float(np.median(together))
    return {"seeds": seeds, "max_cycles": max_cycles, "one_at_a_time_episodes_per_s": seeds / a,
            "as_copies_episodes_per_s": seeds / b, "ratio": a / b}


def training_rates(steps: int, learn_steps: int) -> dict[str, float] | None:
    """Agent-steps/s on ring4 in one sitting: the ParallelEnv under the ``qp`` policy (the
    reference: observation → policy → step), the package's vector env in residual mode with
    zero residuals (env + QP + projection + plumbing), the same through SuperSuit — these three
    by wall clock in alternating blocks (:func:`interleaved_rates`) — and residual PPO training
    through the vector env with ``coop-marl train``'s settings for ring4 (the hyper-parameter file:
    copies, worker processes, rollout, batch, epochs, network; one torch thread collecting and the
    cores learning), collection and learning apart.
    None without the ``rl`` extra."""
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return None
    from ..learning import algorithms
    from ..learning.envs import make_vec_env
    from ..learning.train import default_learn_threads, hyperparameters, rollout_clock, unchecked_distributions
    from ..learning.vector import vector_env

    _, hp = hyperparameters("residual_ppo", "ring4")
    copies = hp["num_envs"]

    env, reference_step = _qp_reference()
    blocks, n = 10, len(env.possible_agents)
    loops = {"parallel_qp": (reference_step, n, max(1, steps // blocks))}
    vecs = {"vector_env": vector_env("ring4", copies, "residual", seed=0), "vector_env_scratch": vector_env("ring4", copies, "scratch", seed=0),
            # the training's setting: this process steps a share of the copies while the workers step theirs
            "vector_env_workers": vector_env("ring4", copies, "residual", seed=0, workers=hp["workers"]),
            "supersuit": make_vec_env("ring4", "residual", copies),
            # the vector engine (one VectorSystem over every copy) at 16 and 64 copies, and the per-copy engine at 16
            "engine_16": vector_env("ring4", 16, "residual", seed=0, engine="system"),
            "engine_64": vector_env("ring4", 64, "residual", seed=0, engine="system"),
            "copies_16": vector_env("ring4", 16, "residual", seed=0, engine="copies")}
    for name, vec in vecs.items():
        vec.reset()
        zeros = np.zeros((vec.num_envs, *vec.action_space.shape), dtype=np.float32)
        loops[name] = (lambda vec=vec, zeros=zeros: vec.step(zeros), vec.num_envs, max(1, steps * n // (blocks * vec.num_envs)))
    for step, _, _ in loops.values():  # warm up
        for _ in range(5):
            step()
    out: dict[str, float] = interleaved_rates(loops, blocks)
    env.close()
    for vec in vecs.values():
        vec.close()

    import torch

    torch.set_num_threads(1)
    learn_threads = default_learn_threads()  # as coop-marl train: one thread collecting, these learning
    for key, algorithm, mode in (("training", "residual_ppo", "residual"), ("training_scratch", "ppo", "scratch")):
        _, hp = hyperparameters(algorithm, "ring4")
        kw = {"scale": hp["scale"]} if mode == "residual" else {}
        vec = vector_env("ring4", hp["num_envs"], mode, seed=0, workers=hp["workers"], **kw)
        model = algorithms.get(algorithm).build(vec, hp, 0, "cpu")  # the PPO that coop-marl train builds
        clock = rollout_clock(learn_threads)
        t0 = time.perf_counter()
        with unchecked_distributions():  # as coop-marl train
            model.learn(total_timesteps=learn_steps, callback=clock)
        end = time.perf_counter()
        vec.close()
        total = end - clock.first_start  # steady state: learn()'s one-time first reset of every copy left out
        out[key] = model.num_timesteps / total
        out[f"{key}_collection"] = model.num_timesteps / clock.collecting
        out[f"{key}_learning_share"] = (total - clock.collecting) / total
        out[f"{key}_setup_s"] = clock.first_start - t0
        out[f"{key}_steps"] = model.num_timesteps
        out[f"{key}_workers"] = hp["workers"]  # (each algorithm's own setting in the file)
    out["copies"], out["workers"], out["learn_threads"] = copies, out["training_workers"], learn_threads
    return out


def panda_gym_rate(steps: int) -> float | None:
    """Steps/s of panda-gym's PandaReachJoints-v3 (one Panda, joint actions) under random
    actions, or None when panda-gym is not installed (``pip install 'coop-marl[bench]'``)."""
    try:
        import gymnasium
        import panda_gym  # noqa: F401 (registers the envs)
    except ImportError:
        return None
    from ..sim.world.bullet import quiet_stdout

    with quiet_stdout():
        env = gymnasium.make("PandaReachJoints-v3")
    env.reset(seed=0)
    env.action_space.seed(0)
    pool = [env.action_space.sample() for _ in range(32)]
    k = [0]

    def one():
        _, _, term, trunc, _ = env.step(pool[k[0] % 32])
        k[0] += 1
        if term or trunc:
            env.reset()

    rate = 1.0 / _median_rate(one, max(steps // 5, 10))
    env.close()
    return rate


def lazy_sync(steps: int) -> dict[str, dict[str, float]]:
    """Kinematic env step [s] with lazy PyBullet syncing (the default) and with every arm
    synced every step, random actions: ring4 and a line of 100 arms 3 m apart."""
    out = {}
    for name, make in (("ring4", lambda: parallel_env("ring4", max_cycles=10**9)), ("line100", lambda: _line_env(100, "kinematic"))):
        row = {}
        for lazy in (True, False, True, False):  # alternating rounds
            env = make()
            env.world.lazy_sync = lazy
            t, _ = env_rate(env, steps if name == "ring4" else max(steps // 10, 10))
            row.setdefault("lazy_s" if lazy else "always_s", []).append(t)
            env.close()
        out[name] = {k: float(min(v)) for k, v in row.items()}
        out[name]["ratio"] = out[name]["always_s"] / out[name]["lazy_s"]
    return out


def _big_env_rss(n_big: int) -> tuple[float, float]:
    """In a fresh process: RSS added by an n-arm env after 20 steps, and the peak RSS [MB]."""
    before = _rss_mb()
    env = _line_env(n_big, "kinematic")
    env.reset(seed=0)
    for _ in range(20):
        env.step({a: np.zeros(7) for a in env.agents})
    grown = _rss_mb() - before
    env.close()
    return grown, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory(n_big: int, resets: int) -> dict[str, float]:
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1) as pool:
        big, peak = pool.apply(_big_env_rss, (n_big,))
    small = parallel_env("ring4")
    small.reset(seed=0)
    samples = []
    for k in range(resets):
        small.reset(seed=k)
        if k in (resets // 10, resets - 1):
            samples.append(_rss_mb())
    small.close()
    return {"arms": n_big, "env_rss_mb": big, "peak_rss_mb": peak, "resets": resets, "rss_growth_mb": samples[-1] - samples[0]}


def _many_arms_run(n: int, steps: int) -> dict[str, float]:
    """In a fresh process: an n-arm kinematic iiwa line (line100's scenario with ``num_arms = n``):
    the env's build [s], the RSS it adds [MB] (then per arm), ``qp_observer``'s step per arm [s];
    then how many arms got a PyBullet body while stepping (over shared shapes, from
    ``SHARED_FROM`` arms, one is made when a question first needs it: none here, 3 m apart), the
    time to make every other and the RSS with every body made."""
    import coop_marl.policies as pols

    before = _rss_mb()
    t0 = time.perf_counter()
    env = parallel_env("line100", num_arms=n, max_cycles=10**9)
    built = time.perf_counter() - t0
    obs, _ = env.reset(seed=0)
    policy = pols.make("qp_observer", env)
    policy.reset(0)
    held = [obs]

    def one():
        held[0] = env.step(policy(held[0]))[0]

    for _ in range(3):
        one()
    step = _median_rate(one, steps, batches=5)  # the median of five batches: a slow spell of the machine counts once
    grown = _rss_mb() - before
    made = env.world.made_arms  # arms over shared shapes get a PyBullet body when a question first needs one
    t0 = time.perf_counter()
    env.world.sync()  # every arm's body made (what a save or client_id asks for)
    make_all = time.perf_counter() - t0
    grown_all = _rss_mb() - before
    env.close()
    return {"arms": n, "build_s": built, "rss_mb": grown, "mb_per_arm": grown / n, "step_per_arm_s": step / n,
            "bodies_made_stepping": made, "make_every_body_s": make_all, "rss_every_body_mb": grown_all,
            "mb_per_arm_every_body": grown_all / n}


def many_arms(sizes: tuple[int, ...], steps: int) -> list[dict[str, float]]:
    """:func:`_many_arms_run` of each size, each in its own fresh process (one at a time: the
    largest takes most of the machine's memory there is to measure)."""
    import multiprocessing

    out = []
    for n in sizes:
        with multiprocessing.get_context("spawn").Pool(1) as pool:
            out.append(pool.apply(_many_arms_run, (n, max(2, steps * 100 // max(n, 100)))))  # some 100 * steps arm-steps a batch
    return out


def two_envs(steps: int) -> dict[str, float]:
    """Steps/s of one ring4 env alone and of each of two stepped in turn in this process."""
    a, b = parallel_env("ring4", max_cycles=10**9), parallel_env("ring4", max_cycles=10**9)
    act = {x: np.zeros(7) for x in a.possible_agents}
    a.reset(seed=0)
    b.reset(seed=0)
    alone, both = [], []
    for _ in range(9):  # alternating rounds, so that a slow spell of the machine hits both sides
        alone.append(_median_rate(lambda: a.step(act), max(1, steps // 9), batches=1))
        both.append(_median_rate(lambda: (a.step(act), b.step(act)), max(1, steps // 9), batches=1) / 2)
    alone, both = float(np.median(alone)), float(np.median(both))
    return {"alone_steps_per_s": 1 / alone, "interleaved_steps_per_s_each": 1 / both, "ratio": alone / both}


def run_bench(out: Path, quick: bool = False) -> dict:
    out = output_folder(out, "out")  # before the measurements: a folder that cannot be written fails now, not after them
    sizes = [1, 4, 16] if quick else [1, 4, 16, 64, 100]
    steps = 30 if quick else 300
    report: dict = {"machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()},
                    "quick": quick, "scaling": []}
    ring = parallel_env("ring4", max_cycles=10**9)
    for physics in ("kinematic", "dynamic"):
        env = parallel_env("ring4", physics=physics, max_cycles=10**9)
        t, _ = env_rate(env, steps * 5)
        env.reset(seed=0)
        report[f"ring4_{physics}"] = {"steps_per_s": 1 / t, "arm_steps_per_s": 4 / t, "floor_s": floor_step(env), "step_s": t,
                                      "pybullet_s": pybullet_time(env, steps * 2)[0]}
        env.close()
    for n in sizes:
        row = {"arms": n}
        for physics in ("kinematic", "dynamic"):
            env = _line_env(n, physics)
            t, _ = env_rate(env, steps)
            env.reset(seed=0)
            row[f"{physics}_step_s"], row[f"{physics}_floor_s"] = t, floor_step(env)
            row[f"{physics}_pybullet_s"] = pybullet_time(env, steps)[0]
            ts, tp = env_rate(env, steps, policies.make("qp", env))
            row[f"{physics}_qp_step_s"], row[f"{physics}_qp_control_s"] = ts, tp
            if physics == "dynamic":
                row["dynamic_worlds"] = len(env.world.clients.worlds)
            env.close()
        if row["dynamic_worlds"] > 1:  # the same arms in one PyBullet world, for comparison
            env = _line_env(n, "dynamic", arms_per_world=0)
            row["dynamic_one_world_step_s"], _ = env_rate(env, steps)
            env.close()
        report["scaling"].append(row)
    report["qp_split"] = qp_split(ring, 50 if quick else 300)
    report["observer"] = observer_cost(50 if quick else 300)
    # blocks of 100 vector steps: a worker woken after another loop's block costs each block's first steps more
    report["training"] = training_rates(200 if quick else 8000, 4096 if quick else 204800)
    report["lazy_sync"] = lazy_sync(steps * 2)
    report["panda_gym_steps_per_s"] = panda_gym_rate(steps * 5)
    report["memory"] = memory(16 if quick else 100, 100 if quick else 1000)
    report["board"] = board_rates(4 if quick else 16, 50 if quick else 300)
    report["many_arms"] = many_arms((100, 300) if quick else (100, 1000, 10_000), 10 if quick else 200)
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1) as pool:  # a fresh process: only the two envs in it
        report["two_envs"] = pool.apply(two_envs, (200 if quick else 2000,))
    ring.close()
    report["goals"] = goals(report)
    (out / "bench.json").write_text(json.dumps(report, indent=1), encoding="utf-8")
    (out / "bench.md").write_text(_markdown(report), encoding="utf-8")
    _plot(report, out / "scaling.png")
    return report


def goals(r: dict) -> list[dict]:
    """The goals of the bench (issue 8) against this run: name, measured, target, met.

    "Flat" memory is read as under 1 MB over the resets, "full speed" for two envs as at least
    0.9 of one env alone; the per-arm and 100-arm goals need a run that reached N ≥ 64.
    """
    out = []

    def goal(name, value, target, met):
        out.append({"goal": name, "measured": value, "target": target, "met": bool(met)})

    k, d, q = r["ring4_kinematic"], r["ring4_dynamic"], r["qp_split"]
    pg = r.get("panda_gym_steps_per_s")
    if pg:
        goal("kinematic ring4 arm-steps/s / panda-gym PandaReachJoints-v3 steps/s", k["arm_steps_per_s"] / pg, "≥ 60",
             k["arm_steps_per_s"] / pg >= 60)
        goal("dynamic ring4 arm-steps/s / panda-gym PandaReachJoints-v3 steps/s", d["arm_steps_per_s"] / pg, "≥ 10",
             d["arm_steps_per_s"] / pg >= 10)
    for name, x in (("kinematic", k), ("dynamic", d)):
        goal(f"{name} env step / PyBullet floor", x["step_s"] / x["floor_s"], "≤ 2", x["step_s"] / x["floor_s"] <= 2)
    ratio = q["compiled_command"] / q["bare_solve"]
    goal("QP command per agent-step (compiled pass) / bare native daqp call", ratio, "≤ 1.5", ratio <= 1.5)
    tr = r.get("training")
    if tr:
        goal("vector env, zero residual / ParallelEnv + qp [agent-steps/s]", tr["vector_env"] / tr["parallel_qp"], "≥ 0.85",
             tr["vector_env"] / tr["parallel_qp"] >= 0.85)
        for key, copies, target in (("engine_16", 16, 3.0), ("engine_64", 64, 5.0)):
            if key in tr:
                ratio = tr[key] / tr["parallel_qp"]
                goal(f"vector engine, {copies} copies of ring4, zero residual / ParallelEnv + qp [agent-steps/s]", ratio,
                     f"≥ {target:g}", ratio >= target)
        # (training against ParallelEnv + qp had a goal once; withdrawn: learning per sample is its floor)
    if "board" in r:
        b = r["board"]
        goal(f"board, qp_observer on ring4, {b['seeds']} seeds as copies / one episode at a time [episodes/s]", b["ratio"],
             "> 1", b["ratio"] > 1)
    many = {row["arms"]: row for row in r.get("many_arms", ())}
    if 100 in many and len(many) > 1:
        big = max(many)
        ratio = many[big]["step_per_arm_s"] / many[100]["step_per_arm_s"]
        goal(f"qp_observer step per arm, {big:,} kinematic iiwa / 100", ratio, "≤ 1.5", ratio <= 1.5)
        if big >= 10_000:
            x = many[big]
            goal(f"build of {big:,} kinematic iiwa [s] (bodies made on first need)", x["build_s"], "≤ 120", x["build_s"] <= 120)
            whole = x["build_s"] + x.get("make_every_body_s", 0.0)
            goal(f"build of {big:,} kinematic iiwa, every body made [s]", whole, "≤ 120", whole <= 120)
            rss = x.get("rss_every_body_mb", x["rss_mb"])
            goal(f"RSS of {big:,} kinematic iiwa, every body made [GB]", rss / 1024, "≤ 12", rss <= 12 * 1024)
        if 1000 in many:
            per = many[1000].get("mb_per_arm_every_body", many[1000]["mb_per_arm"])
            goal("memory per arm at 1,000 arms, every body made [MB]", per, "≤ 1.5", per <= 1.5)
    if "observer" in r:
        goal("qp_observer controller / qp controller (ring4)", r["observer"]["ratio"], "≤ 1.2", r["observer"]["ratio"] <= 1.2)
    by = {row["arms"]: row for row in r["scaling"]}
    if 4 in by and max(by) >= 64:
        big = max(by)
        for key, label in (("kinematic_step_s", "kinematic step"), ("dynamic_step_s", "dynamic step"), ("kinematic_qp_control_s", "QP control")):
            ratio = (by[big][key] / big) / (by[4][key] / 4)
            goal(f"per-arm {label}, N={big} / N=4", ratio, "≤ 1.0", ratio <= 1.0)
    m, t = r["memory"], r["two_envs"]
    goal(f"RSS growth over {m['resets']} resets [MB]", m["rss_growth_mb"], "flat (< 1)", abs(m["rss_growth_mb"]) < 1)
    goal("two envs in one process, each / alone", t["ratio"], "≥ 0.9", t["ratio"] >= 0.9)
    return out


def _where(workers: int) -> str:
    """Where a loop's copies are stepped, in words."""
    return "in this process" if not workers else f"this process and {workers} worker{'s' if workers > 1 else ''} (two cores)"


def _training_lines(tr: dict | None) -> list[str]:
    if not tr:
        return ["Training rows: not measured (install the rl extra)."]
    ref = tr["parallel_qp"]
    return ["## Training plumbing and training (ring4, agent-steps/s, one sitting)", "",
            "| path | agent-steps/s | / ParallelEnv + qp |", "|---|---:|---:|",
            f"| ParallelEnv + qp policy (reference) | {ref:,.0f} | 1.00 |",
            f"| coop_marl.vector_env, residual, zero actions ({tr['copies']} copies) | {tr['vector_env']:,.0f} | {tr['vector_env'] / ref:.2f} |",
            f"| coop_marl.vector_env, from scratch (through Π), zero actions ({tr['copies']} copies) | {tr['vector_env_scratch']:,.0f} | {tr['vector_env_scratch'] / ref:.2f} |",
            f"| coop_marl.vector_env, residual, zero actions, {_where(tr['workers'])} (training's setting) | {tr['vector_env_workers']:,.0f} | {tr['vector_env_workers'] / ref:.2f} |",
            f"| SuperSuit vec env, residual, zero actions ({tr['copies']} copies) | {tr['supersuit']:,.0f} | {tr['supersuit'] / ref:.2f} |",
            *[f"| coop_marl.vector_env, residual, zero actions, {label} | {tr[key]:,.0f} | {tr[key] / ref:.2f} |"
              for key, label in (("copies_16", "16 copies each its own env (engine='copies')"),
                                 ("engine_16", "16 copies as one system (engine='system')"),
                                 ("engine_64", "64 copies as one system (engine='system')")) if key in tr],
            f"| residual PPO training (collection + learning; {_where(tr.get('training_workers', tr['workers']))}) | {tr['training']:,.0f} | {tr['training'] / ref:.2f} |",
            f"| residual PPO, collection only | {tr['training_collection']:,.0f} | {tr['training_collection'] / ref:.2f} |",
            f"| PPO from scratch training (through Π; {_where(tr.get('training_scratch_workers', tr['workers']))}) | {tr['training_scratch']:,.0f} | {tr['training_scratch'] / ref:.2f} |",
            f"| PPO from scratch, collection only | {tr['training_scratch_collection']:,.0f} | {tr['training_scratch_collection'] / ref:.2f} |",
            "", "The rows above the training ones are wall-clock rates of whole loops (observation → policy → step for the "
            "reference), timed in alternating blocks in one sitting; training is timed right after them.",
            "", f"Each training row is one run of {tr['training_steps']:,} agent-steps. "
            f"Learning takes {tr['training_learning_share']:.0%} of the residual training's wall time ({tr['training_scratch_learning_share']:.0%} from scratch) (PPO's epochs over each rollout, "
            f"{tr['learn_threads']} torch threads; collection on one). The training rows are from the first rollout on: "
            f"`learn()`'s one-time set-up before it (the first reset of every copy, {tr.get('training_setup_s', float('nan')):.2f} s "
            "here) is left out, as a long run spreads it over hundreds of rollouts."]


def _many_arms_lines(rows: list[dict]) -> list[str]:
    """The bench's Markdown section of many kinematic arms, one row per size."""
    if not rows:
        return []
    L: list[str] = []
    ref = next((x for x in rows if x["arms"] == 100), rows[0])
    L += ["## Many arms (kinematic iiwa on a line, each size in a fresh process)", "",
          "| arms | build [s] | RSS added [MB] | per arm [MB] | qp_observer step per arm [µs] | / 100 arms "
          "| bodies made stepping | every body made [s] | per arm, every body [MB] |", "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    L += [f"| {x['arms']:,} | {x['build_s']:.1f} | {x['rss_mb']:,.0f} | {x['mb_per_arm']:.3f} | {x['step_per_arm_s'] * 1e6:.2f} | "
          f"{x['step_per_arm_s'] / ref['step_per_arm_s']:.2f} | {x.get('bodies_made_stepping', x['arms']):,} | "
          f"{x.get('make_every_body_s', 0.0):.1f} | {x.get('mb_per_arm_every_body', x['mb_per_arm']):.3f} |" for x in rows]
    L += ["", "From `SHARED_FROM` arms on (kinematic), an arm gets its PyBullet body when a question first needs it "
          "(a closest-point query, save, `client_id`); 'every body made' is the time to make the rest after the steps.", ""]
    return L


def _markdown(r: dict) -> str:
    us = lambda s: f"{s * 1e6:,.1f}"
    L = ["# coop-marl bench", "", f"{r['machine']['platform']}, Python {r['machine']['python']}, {r['machine']['cpus']} CPUs"
         + (" (quick run)" if r["quick"] else ""), "", "## Goals", "", "| goal | measured | target | met |", "|---|---:|---:|---|"]
    L += [f"| {g['goal']} | {g['measured']:,.{0 if abs(g['measured']) >= 100 else 2}f} | {g['target']} | {'yes' if g['met'] else '**no**'} |"
          for g in r["goals"]]
    pg = r.get("panda_gym_steps_per_s")
    L += ["", f"panda-gym PandaReachJoints-v3 in this run: {pg:,.0f} steps/s (one Panda arm)." if pg else
          "panda-gym is not installed: the comparisons with it need `pip install 'coop-marl[bench]'`."]
    lz = r.get("lazy_sync")
    if lz:
        L += ["", "## Lazy PyBullet sync (kinematic, random actions; env step [µs])", "",
              "| scenario | lazy (default) | every arm synced every step | ratio |", "|---|---:|---:|---:|"]
        L += [f"| {name} | {us(x['lazy_s'])} | {us(x['always_s'])} | {x['ratio']:.2f} |" for name, x in lz.items()]
    L += ["", "## ring4, random actions (one process)", "",
         "| physics | env steps/s | arm-steps/s | step [µs] | PyBullet floor [µs] | step / floor | inside PyBullet [µs] | arm-steps/s / panda-gym if the step were PyBullet alone |",
         "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for physics in ("kinematic", "dynamic"):
        x = r[f"ring4_{physics}"]
        alone = f"{4 / x['pybullet_s'] / pg:,.1f}" if pg and x["pybullet_s"] > 0 else "–"
        L.append(f"| {physics} | {x['steps_per_s']:,.0f} | {x['arm_steps_per_s']:,.0f} | {us(x['step_s'])} | {us(x['floor_s'])} | "
                 f"{x['step_s'] / x['floor_s']:.2f} | {us(x['pybullet_s'])} | {alone} |")
    L += ["", "The floor is the PyBullet calls a step would make without our kinematics (reset, read, Jacobian, "
          "closest points for every arm); \"inside PyBullet\" is the time the env's step spends in PyBullet calls under "
          "random actions (kinematic: only the closest-point queries of pairs within the influence distance and the "
          "poses they need)."]
    q = r["qp_split"]
    L += ["", "## QP policy per agent-step (ring4)", "",
          f"The compiled pass (`coop_marl.control.batch`{'' if q['batched'] else ', **off in this install**'}): every arm's "
          f"command of a step in one call, {us(q['compiled_command'])} µs per agent-step against {us(q['bare_solve'])} µs for "
          f"one bare native daqp call (`daqp.solve`) on the same QPs: {q['compiled_command'] / q['bare_solve']:.2f}×.", "",
          "The per-arm reference path (`DistributedQP.command` on a local view):", "",
          "| local view | terms | solve (ours) | controller rest | command total | bare native daqp | command / bare |", "|---:|---:|---:|---:|---:|---:|---:|",
          f"| {us(q['local_view'])} | {us(q['terms'])} | {us(q['solve'])} | {us(q['overhead'])} | {us(q['command'])} | {us(q['bare_solve'])} | {q['command'] / q['bare_solve']:.1f} |",
          "", "Solver options on the same QPs (median µs per solve; ProxSuite's per QP of a batch of 240, its set-up apart): "
          + ", ".join(f"{k} {us(v)}" for k, v in sorted(q["backends"].items(), key=lambda kv: kv[1])),
          "", f"qp_observer against qp, controller per agent-step on ring4 (alternating rounds): {us(r['observer']['qp_observer'])} µs "
          f"against {us(r['observer']['qp'])} µs, ratio {r['observer']['ratio']:.2f}",
          ""] + _training_lines(r.get("training")) + [
          "", "## Scaling (line of N arms 3 m apart; per arm [µs])", "",
          "| N | kinematic step | floor | dynamic step | floor | PyBullet worlds | dynamic step, one world | QP control (kinematic) | env steps/s (kinematic) |",
          "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for row in r["scaling"]:
        n = row["arms"]
        one = row.get("dynamic_one_world_step_s")
        L.append(f"| {n} | {us(row['kinematic_step_s'] / n)} | {us(row['kinematic_floor_s'] / n)} | {us(row['dynamic_step_s'] / n)} | "
                 f"{us(row['dynamic_floor_s'] / n)} | {row.get('dynamic_worlds', 1)} | {us(one / n) if one else '–'} | "
                 f"{us(row['kinematic_qp_control_s'] / n)} | {1 / row['kinematic_step_s']:,.0f} |")
    L += ["", "Dynamic mode steps arms that cannot touch each other in separate PyBullet worlds of at most "
          f"`arms_per_world` arms (the scenario key; {DEFAULT_ARMS_PER_WORLD} by default); \"one world\" is the same env "
          "with every arm in one PyBullet world (`arms_per_world = 0`)."]
    by = {row["arms"]: row for row in r["scaling"]}
    if 4 in by and max(by) >= 64:
        big = max(by)
        for key in ("kinematic_step_s", "kinematic_qp_control_s", "dynamic_step_s", "dynamic_pybullet_s", "dynamic_floor_s",
                    "dynamic_one_world_step_s"):
            if key in by[big]:  # (at N = 4 the arms share one world: its step is the reference of both)
                small = by[4].get(key, by[4]["dynamic_step_s"] if key == "dynamic_one_world_step_s" else None)
                L.append(f"\nper-arm {key[:-2].replace('_', ' ')}, N={big} / N=4: {(by[big][key] / big) / (small / 4):.2f}")
        L.append(f"\n{big}-arm QP control step: {by[big]['kinematic_qp_control_s'] * 1e3:.2f} ms")
    b = r.get("board")
    if b:
        L += ["", "## The board's seeds as copies of one system", "",
              f"- qp_observer on ring4, {b['seeds']} seeds of {b['max_cycles']} steps: {b['as_copies_episodes_per_s']:.2f} episodes/s "
              f"as copies (`--engine system`) vs {b['one_at_a_time_episodes_per_s']:.2f} one at a time (ratio {b['ratio']:.2f})"]
    m, t = r["memory"], r["two_envs"]
    L += ["", "## Memory and isolation", "",
          f"- {m['arms']}-arm env (fresh process): {m['env_rss_mb']:.1f} MB RSS added; that process's peak {m['peak_rss_mb']:.0f} MB",
          f"- RSS growth over {m['resets']} resets of ring4 (after the first tenth): {m['rss_growth_mb']:+.2f} MB",
          f"- two ring4 envs in one process (a fresh one): {t['interleaved_steps_per_s_each']:,.0f} steps/s each vs {t['alone_steps_per_s']:,.0f} alone (ratio {t['ratio']:.2f})", ""]
    L += _many_arms_lines(r.get("many_arms") or [])
    return "\n".join(L)


def _plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([row["arms"] for row in r["scaling"]])
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, label in (("kinematic_step_s", "env step, kinematic"), ("kinematic_floor_s", "PyBullet floor, kinematic"),
                       ("dynamic_step_s", "env step, dynamic"), ("kinematic_qp_control_s", "QP control")):
        ax.loglog(n, [row[key] / row["arms"] * 1e6 for row in r["scaling"]], "o-", label=label)
    ax.set(xlabel="arms N", ylabel="cost per arm [µs]", title="per-arm cost against N")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("bench"), help="folder for bench.md, bench.json, scaling.png (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="small sizes and few steps (a smoke run)")


def main(args: argparse.Namespace) -> int:
    output_folder(args.out)  # (a file there, or a folder that cannot be made: refused before the measurements)
    run_bench(args.out, args.quick)
    print((args.out / "bench.md").read_text(encoding="utf-8"))
    return 0
