"""One leaderboard episode: a (policy, scenario, seed) job rolled out and measured.

Shared by the local leaderboard, its worker processes and the Ray backend, so that every
backend gives the same numbers for the same seeds.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import policies
from ..env import parallel_env
from ..errors import ScenarioWarning, TransferWarning
from ..learning.algorithms import ALGORITHMS
from .metrics import METRICS, Episode

__all__ = ["EpisodeResult", "Job", "run_episode"]


@dataclass(frozen=True)
class Job:
    """One (policy, scenario, seed) episode."""

    policy: str
    scenario: str
    seed: int
    checkpoint: str | None = None
    max_cycles: int | None = None
    trust: bool = False
    label: str | None = None  # the row's name in the reports (default: the policy's)

    @property
    def row(self) -> str:
        return self.label or self.policy


@dataclass
class EpisodeResult:
    job: Job
    metrics: dict[str, float] = field(default_factory=dict)
    error_curve: list[float] = field(default_factory=list)
    mu_curve: list[float] = field(default_factory=list)
    failed: str | None = None
    dt: float = 0.02


def run_episode(job: Job, options: dict | None = None) -> EpisodeResult:
    """Roll out one episode and measure it with every registered metric
    (:mod:`coop_marl.benchmark.metrics`); an exception becomes a failed result. ``options``:
    keyword arguments of the policy (``{"threshold": 2e-5}`` for ``qp_event``; the board gives none)."""
    result = EpisodeResult(job)
    env = None
    try:
        overrides = {} if job.max_cycles is None else {"max_cycles": job.max_cycles}
        with warnings.catch_warnings():  # the board says once which events its cap cuts (leaderboard.warn_capped)
            warnings.filterwarnings("ignore", message=r".*come after the episode's last step", category=ScenarioWarning)
            env = parallel_env(job.scenario, **overrides)
        kwargs = {**(options or {}), **({} if job.checkpoint is None else {"path": job.checkpoint})}
        if job.trust and policies.is_learned(job.policy):  # --trust-checkpoint is the learned rows' (the others take no checkpoint)
            import torch

            torch.set_num_threads(1)  # an SB3 or RLlib actor in torch: a small MLP, more threads only contend
            kwargs["trust"] = True
        if job.policy == "random":
            kwargs["seed"] = job.seed
        with warnings.catch_warnings():  # the board sums a row's transfer up once (leaderboard.check_policies)
            warnings.simplefilter("ignore", TransferWarning)
            policy = policies.make(job.policy, env, **kwargs)
        obs, infos = env.reset(seed=job.seed)
        policy.reset(job.seed)
        algorithm = ALGORITHMS.get(job.policy)
        uses_qp = policy.name.startswith("qp") or (algorithm is not None and algorithm.mode in ("residual", "gate"))
        ep = Episode(env, job.policy, uses_qp, last=dict(infos))
        measures = [cls() for cls in METRICS.values()]
        while env.agents:
            t0 = time.perf_counter()
            actions = policy(obs)
            ep.control_seconds += time.perf_counter() - t0
            ep.agent_steps += len(actions)
            obs, rewards, _, _, infos = env.step(actions)
            ep.error_curve.append(float(np.mean([i["tracking_error"] for i in infos.values()])))
            ep.mu_curve.append(float(np.mean([i["manipulability"] for i in infos.values()])))
            ep.last.update(infos)
            for m in measures:
                m.step(ep, rewards, infos)
        result.metrics = {m.key: m.value(ep) for m in measures}
        result.error_curve, result.mu_curve, result.dt = ep.error_curve, ep.mu_curve, env.scenario.dt
    except Exception as e:  # one failing policy must not stop the leaderboard
        result.failed = f"{type(e).__name__}: {e}"
        result.metrics = {}
        if os.environ.get("COOP_MARL_DEBUG"):  # coop-marl --debug
            traceback.print_exc(file=sys.stderr)
    finally:
        if env is not None:
            env.close()
    return result
