"""Scale-out on Ray (the ``ray`` extra): leaderboard episodes, and training runs, as Ray tasks.

    coop-marl leaderboard --backend ray                      # a local Ray runtime
    coop-marl leaderboard --backend ray --address auto       # the cluster this machine joined
    coop-marl train --seeds 0 1 2 3 4 --backend ray          # one task per training run

Each (policy, scenario, seed) episode is one task running :func:`coop_marl.benchmark.rollout.run_episode`,
so the numbers are those of the local backend for the same seeds.
"""

from __future__ import annotations

from collections.abc import Callable

from ..errors import CoopMarlError
from .rollout import run_episode

#: how often Ray runs an episode again whose worker process died (a crash, a node lost)
MAX_RETRIES = 3


def run_on_ray(work: list, address: str | None = None, on_result: Callable[[object], object] | None = None,
               fn: Callable[[object], object] = run_episode, num_cpus: float = 1) -> list:
    """Run ``fn(job)`` for every job as a Ray task (default: a leaderboard episode); results in
    the order of ``work``. ``on_result`` sees each result as it arrives. A task whose worker dies
    is run again, up to :data:`MAX_RETRIES` times (an exception inside an episode is not: it is
    a failed result already; one inside another ``fn`` is raised here)."""
    try:
        import ray
    except ImportError:
        raise CoopMarlError("--backend ray needs Ray: pip install 'coop-marl[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    try:
        task = ray.remote(num_cpus=num_cpus, max_retries=MAX_RETRIES, retry_exceptions=False)(fn)
        refs = [task.remote(job) for job in work]
        index = {ref: k for k, ref in enumerate(refs)}
        results: list = [None] * len(refs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                results[index[ref]] = ray.get(ref)
                if on_result:
                    on_result(results[index[ref]])
        return results
    finally:
        if started:
            ray.shutdown()
