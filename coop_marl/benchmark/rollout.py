"""One leaderboard episode: a (policy, scenario, seed) job rolled out and measured.

Shared by the local leaderboard, its worker processes and the Ray backend, so that every
backend gives the same numbers for the same seeds.
"""

from __future__ import annotations

import math
import sys
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from .. import policies
from ..control.controller import QP_STATUS
from ..env import parallel_env

__all__ = ["EpisodeResult", "Job", "is_violation", "run_episode"]

_ELASTIC, _FAILED = QP_STATUS.index("elastic"), QP_STATUS.index("failed")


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


def is_violation(info: dict, d_safe: float) -> bool:
    """One agent-step breaks a constraint: a joint-angle or joint-velocity limit, or a distance
    below d_safe [m]. Every report of this package counts violations with this."""
    return bool(info["joint_limit_violation"] or info["velocity_limit_violation"] or info["min_obstacle_distance"] < d_safe)


def _policy_links(policy_name: str, env) -> int:
    n = env.scenario.num_arms
    if policy_name == "qp_central":
        return n * (n - 1) // 2
    if policy_name in ("zero", "random"):
        return 0
    return env.topology.num_links


def run_episode(job: Job) -> EpisodeResult:
    """Roll out one episode and measure it; an exception becomes a failed result."""
    result = EpisodeResult(job)
    env = None
    try:
        overrides = {} if job.max_cycles is None else {"max_cycles": job.max_cycles}
        env = parallel_env(job.scenario, **overrides)
        kwargs = {} if job.checkpoint is None else {"path": job.checkpoint}
        if job.trust:  # an SB3 or RLlib actor in torch: a small MLP, more threads only contend
            import torch

            torch.set_num_threads(1)
        if job.trust:
            kwargs["trust"] = True
        if job.policy == "random":
            kwargs["seed"] = job.seed
        policy = policies.make(job.policy, env, **kwargs)
        obs, infos = env.reset(seed=job.seed)
        policy.reset(job.seed)
        d_safe = env.scenario.gains.d_safe
        team_return, control_time, agent_steps = 0.0, 0.0, 0
        errors, mus, min_dist, violations, elastic, failed = [], [], math.inf, 0, 0, 0
        last = dict(infos)
        while env.agents:
            t0 = time.perf_counter()
            actions = policy(obs)
            control_time += time.perf_counter() - t0
            agent_steps += len(actions)
            obs, rewards, _, _, infos = env.step(actions)
            team_return += float(np.mean(list(rewards.values())))
            e = [i["tracking_error"] for i in infos.values()]
            errors.append(float(np.mean(e)))
            mus.append(float(np.mean([i["manipulability"] for i in infos.values()])))
            for i in infos.values():
                min_dist = min(min_dist, i["min_obstacle_distance"])
                violations += is_violation(i, d_safe)
                elastic += i.get("qp_status") == _ELASTIC
                failed += i.get("qp_status") == _FAILED
            last.update(infos)
        active = [a for a, on in zip(env.possible_agents, env.schedule.active) if on]
        is_qp = policy.name.startswith("qp") or job.policy.startswith("residual")
        n = max(agent_steps, 1)
        result.metrics = {
            "team_return": team_return,
            "final_error_mm": 1e3 * float(np.mean([last[a]["tracking_error"] for a in active])),
            "mean_error_mm": 1e3 * float(np.mean(errors)),
            "mean_mu": float(np.mean(mus)),
            "min_distance_mm": 1e3 * min_dist,
            "violations": float(violations),
            "links": float(_policy_links(job.policy, env)),
            "controller_us": 1e6 * control_time / n,
            "elastic_rate": elastic / n if is_qp else math.nan,
            "failed_rate": failed / n if is_qp else math.nan,
        }
        result.error_curve, result.mu_curve, result.dt = errors, mus, env.scenario.dt
    except Exception as e:  # one failing policy must not stop the leaderboard
        result.failed = f"{type(e).__name__}: {e}"
        result.metrics = {}
        traceback.print_exc(file=sys.stderr)
    finally:
        if env is not None:
            env.close()
    return result
