"""A scenario's evaluation seeds as copies of one system: the board's episodes of a QP row
stepped by one :class:`~coop_marl.engine.VectorSystem` (``coop-marl leaderboard --engine system``).

Each seed is a copy with its own world, random generator, events, channel and agents; the
row's compiled QP pass (:class:`~coop_marl.control.batch.BatchQP`) commands the live arms of
every copy at once, and each copy's episode goes on as the env's would: the env's checks and
clipping of the commands, its agents leaving, joining and ending, its infos with the QP's
annotations, and every metric fed as :func:`~coop_marl.benchmark.rollout.run_episode` feeds it.
The records are one-episode-at-a-time's but for the wall times: ``qp_solve_time`` and the
controller time (``controller_us``) are the batched pass's time shared over the arms it
commanded (``tests/benchmark/test_copies.py`` compares the rest, the curves included).

It serves the QP family's rows whose compiled pass stands for the controller (``qp``,
``qp_observer`` and their variants) with the channel's default protocol; :func:`seeds_unfit`
says why another row is not (the learned rows, ``qp_central``, ``qp_event``, ``qp_aware``,
``zero``, ``random``), and :func:`run_seeds` runs those one episode at a time.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
import warnings
from dataclasses import dataclass

import numpy as np
from gymnasium.utils import seeding

from .. import policies
from ..comm.protocol import Protocol
from ..control.policy import QPPolicy
from ..engine import VectorSystem
from ..env import parallel_env
from ..errors import CoopMarlError, TransferWarning
from ..sim import kernels
from ..system import TOL
from ..views.episodes import EpisodeBook
from ..views.step import INFO_KEYS, StepRecord
from .metrics import METRICS, Episode
from .rollout import EpisodeResult, Job, run_episode

__all__ = ["run_seeds", "seeds_unfit"]


def _unfit(policy, env) -> str:
    """Why ``policy`` on ``env`` cannot command copies of one system ('' when it can)."""
    if not isinstance(policy, QPPolicy):
        return f"policy {policy.name!r} is no QP of the compiled pass (only the QP family's rows are stepped as copies)"
    if policy.batch is None:
        return f"policy {policy.name!r}: its controller has no compiled pass (a solver or term the pass does not stand for)"
    if policy.centralised:
        return f"policy {policy.name!r} hears every arm (all-to-all): the system's copies hear their own graph only"
    if env.protocol != Protocol():
        return f"policy {policy.name!r} installs a protocol of its own ({env.protocol.describe()}); the system carries the default one"
    return ""


def _probe(job: Job):
    """The env of ``job``'s scenario and the row's policy on it (what its seeds' copies take the QP pass from)."""
    env = parallel_env(job.scenario, **({} if job.max_cycles is None else {"max_cycles": job.max_cycles}))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TransferWarning)
            return env, policies.make(job.policy, env)
    except BaseException:
        env.close()
        raise


def seeds_unfit(job: Job) -> str:
    """Why the seeds of ``job``'s row and scenario cannot be stepped as copies of one system ('' when they can)."""
    if job.checkpoint is not None or policies.is_learned(job.policy):
        return f"policy {job.policy!r} is learned: its network acts on a batch of another size there (round-off)"
    env, policy = _probe(job)
    try:
        return _unfit(policy, env)
    finally:
        env.close()


@dataclass
class _CopyView:
    """What the metrics read of an env (:class:`~coop_marl.benchmark.metrics.Episode`), of one copy."""

    scenario: object
    possible_agents: list
    schedule: object
    topology: object


def run_seeds(jobs: list[Job]) -> list[EpisodeResult]:
    """The episodes of ``jobs`` (one row and scenario, their seeds) as copies of one system, in
    the order of ``jobs``; a row the system cannot step (:func:`seeds_unfit`) runs one episode at
    a time. An exception fails every episode of the group, as it fails one in :func:`run_episode`."""
    first = jobs[0]
    key = (first.policy, first.scenario, first.checkpoint, first.max_cycles, first.trust, first.label)
    for j in jobs[1:]:
        if (j.policy, j.scenario, j.checkpoint, j.max_cycles, j.trust, j.label) != key:
            raise CoopMarlError(f"run_seeds() takes the seeds of one row and scenario; got {first} and {j}")
    if first.checkpoint is not None or policies.is_learned(first.policy):
        return [run_episode(j) for j in jobs]
    try:
        env, policy = _probe(first)
    except Exception:  # run_episode reports it, episode by episode
        return [run_episode(j) for j in jobs]
    try:
        if _unfit(policy, env):
            return [run_episode(j) for j in jobs]
        scenario, agents, max_cycles, batch = env.scenario, list(env.possible_agents), env.max_cycles, policy.batch
        uses_qp = policy.name.startswith("qp")
    finally:
        env.close()
    try:
        return _run(jobs, scenario, agents, max_cycles, batch, uses_qp)
    except Exception as e:  # as run_episode: one failing row must not stop the leaderboard
        if os.environ.get("COOP_MARL_DEBUG"):
            traceback.print_exc(file=sys.stderr)
        return [EpisodeResult(j, failed=f"{type(e).__name__}: {e}") for j in jobs]


def _run(jobs: list[Job], scenario, agents: list[str], max_cycles: int, batch, uses_qp: bool) -> list[EpisodeResult]:
    job = jobs[0]
    k_copies, n = len(jobs), scenario.num_arms
    sys_ = VectorSystem([scenario] * k_copies)
    try:
        rngs = [seeding.np_random(int(j.seed))[0] for j in jobs]
        sys_.reset_copies(range(k_copies), rngs)
        d_safe, s = scenario.gains.d_safe, scenario
        index = {a: i for i, a in enumerate(agents)}
        live = [[a for a, on in zip(agents, c.schedule.active) if on] for c in sys_.copies]  # each copy's agents, in their order
        book = EpisodeBook([n] * k_copies, [max_cycles] * k_copies, [s.terminate_on_collision] * k_copies)
        for c, own in enumerate(sys_.copies):
            book.start(c, own.schedule.active)
        eps, measures = [], []
        zeros = np.zeros(n, dtype=bool)
        for c, own in enumerate(sys_.copies):
            view = sys_.view(c)
            infos = StepRecord.of(view, d_safe, zeros, zeros, view.min_distance <= 0.0).infos(agents, _load(view))
            view_env = _CopyView(own.scenario, agents, own.schedule, own.topology)
            eps.append(Episode(view_env, job.policy, uses_qp, last={a: infos[a] for a in live[c]}))
            measures.append([cls() for cls in METRICS.values()])
        off, m = sys_.offsets, sys_.robot.dof
        running = [bool(x) for x in live]
        while any(running):
            mask = book.live
            arms = np.flatnonzero(mask)
            t0 = time.perf_counter()
            u, status, slack, seconds = batch(sys_, arms, False)
            spent = time.perf_counter() - t0
            share = seconds / len(arms)
            codes, slacks = status.tolist(), slack.tolist()
            # the env's checks and clipping of each live agent's command (check_dict's fast path)
            commands, vel_violation = np.zeros((sys_.num_arms, m)), np.zeros(sys_.num_arms, dtype=bool)
            if not kernels.clip_commands(np.ascontiguousarray(u[arms]), arms, sys_.vmax, TOL, commands, vel_violation):
                raise CoopMarlError(f"the QP pass gave a non-finite command at arm rows {arms[~np.isfinite(u[arms]).all(axis=1)].tolist()}")
            applied, joint_violation, fired = sys_.advance(commands, rngs)
            snap = sys_.snapshot
            collision = snap.min_distance <= 0.0
            rewards = sys_.rewards(applied, joint_violation, vel_violation, mask).tolist()
            # every arm's info columns once (the env's record of the step)
            cols = StepRecord.of(snap, d_safe, joint_violation, vel_violation, collision).columns()
            out = book.step(sys_.steps, [f if running[c] else () for c, f in enumerate(fired)], collision)
            for c in range(k_copies):
                if not running[c]:
                    continue
                lo, hi = off[c], off[c + 1]
                ep, before = eps[c], live[c]
                ep.control_seconds += spent * len(before) / len(arms)
                ep.agent_steps += len(before)
                joined = [agents[k - lo] for k in out.joined if lo <= k < hi]
                reported = before + joined
                rows = [lo + index[a] for a in reported]
                commanded = set(before)
                step_infos_ = {}
                for a, i in zip(reported, rows):  # the env's info dict, and the QP's report of the command it gave (its annotation)
                    info = {key: col[i] for key, col in zip(INFO_KEYS, cols)}
                    if a in commanded:
                        info.update({"qp_status": codes[i], "qp_slack": slacks[i], "qp_solve_time": share})
                    step_infos_[a] = info
                step_rewards = {a: rewards[i] for a, i in zip(reported, rows)}
                ep.error_curve.append(float(snap.tracking_error[rows].mean()))  # (np.mean of the infos' values, in their order)
                ep.mu_curve.append(float(snap.true.manipulability[rows].mean()))
                ep.last.update(step_infos_)
                for x in measures[c]:
                    x.step(ep, step_rewards, step_infos_)
                # the agents after the step (the book's, in the env's order)
                if out.out_of_time[c]:
                    live[c] = []
                elif out.terminated is not None or joined:
                    live[c] = [a for a in reported if book.live[lo + index[a]]]
                running[c] = bool(live[c])
        return [EpisodeResult(j, metrics={x.key: x.value(ep) for x in ms}, error_curve=ep.error_curve, mu_curve=ep.mu_curve,
                              dt=scenario.dt) for j, ep, ms in zip(jobs, eps, measures)]
    finally:
        sys_.close()


def _load(view) -> tuple[list, list, list]:
    """The load columns of an info (messages, link copies, bytes) of a copy's snapshot, as the env makes them."""
    return (view.sent.astype(np.int64).tolist(), view.link_messages.tolist(), (view.link_messages * view.message_bytes).tolist())
