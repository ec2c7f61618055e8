"""A board row's seeds as copies of one system: the records of one episode at a time."""

from __future__ import annotations

import math

import pytest

from coop_marl.benchmark.copies import run_seeds, seeds_unfit
from coop_marl.benchmark.rollout import Job, run_episode
from coop_marl.errors import CoopMarlError

#: wall times: the batched pass's time shared over its arms, not one episode's own
WALL = {"controller_us"}


def _same(a, b) -> None:
    assert a.failed is None and b.failed is None, (a.failed, b.failed)
    assert a.metrics.keys() == b.metrics.keys()
    for key in a.metrics:
        if key in WALL:
            continue
        x, y = a.metrics[key], b.metrics[key]
        assert x == y or (math.isnan(x) and math.isnan(y)), f"{a.job}: {key} {x!r} one at a time, {y!r} as copies"
    assert a.error_curve == b.error_curve and a.mu_curve == b.mu_curve and a.dt == b.dt


@pytest.mark.parametrize("policy, scenario, max_cycles", [
    ("qp_observer", "ring4", 40),
    ("qp", "faults8", 1120),  # a link down, noise, an arm that leaves at step 750 and joins at 1100, delays
    ("qp_observer", "lossy6", 40),  # each copy's own lossy, late channel
    ("qp", "obstacles6", 40),  # closest points of each copy's own world
    ("qp_observer", "mismatch4", 30),  # dynamic physics with sensor noise: each copy's own generator
])
def test_the_seeds_as_copies_give_the_records_of_one_episode_at_a_time(policy, scenario, max_cycles):
    jobs = [Job(policy, scenario, seed, max_cycles=max_cycles) for seed in (0, 3, 7)]
    assert seeds_unfit(jobs[0]) == ""
    together = run_seeds(jobs)
    assert [r.job for r in together] == jobs
    for job, r in zip(jobs, together):
        _same(run_episode(job), r)
    assert together[0].error_curve != together[1].error_curve  # the seeds' episodes differ: each copy is its own


def test_rows_the_system_cannot_step_say_why_and_run_one_episode_at_a_time():
    for policy, why in (("qp_central", "all-to-all"), ("qp_event", "protocol of its own"), ("zero", "no QP"),
                        ("qp_aware", "protocol of its own")):
        job = Job(policy, "ring4", 0, max_cycles=5)
        assert why in seeds_unfit(job), policy
        (r,) = run_seeds([job])
        _same(run_episode(job), r)
    with pytest.raises(CoopMarlError, match="the seeds of one row and scenario"):
        run_seeds([Job("qp", "ring4", 0), Job("qp", "star6", 1)])


def test_the_board_s_executor_steps_each_cell_s_seeds_together_in_the_order_of_its_work():
    """leaderboard._execute with engine='system', in this process: every job's result at its
    place in the work (cells interleaved), each that of one episode at a time."""
    from coop_marl.benchmark.leaderboard import _execute, seed_groups

    work = [Job(p, sc, seed, max_cycles=15) for sc in ("ring4", "star6") for seed in (0, 1) for p in ("qp", "qp_observer")]
    assert seed_groups(work) == [[0, 2], [1, 3], [4, 6], [5, 7]]
    seen = []
    results = _execute(work, 1, False, "local", None, seen.append, engine="system")
    assert [r.job for r in results] == work and len(seen) == len(work)
    for job, r in zip(work, results):
        _same(run_episode(job), r)
    with pytest.raises(CoopMarlError, match="engine = 'fast'; expected one of"):
        _execute(work, 1, False, "local", None, engine="fast")
    with pytest.raises(CoopMarlError, match="backend 'ray' runs one episode per task"):
        _execute(work, 1, False, "ray", None, engine="system")
