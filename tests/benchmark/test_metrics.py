"""Every leaderboard metric against an independent recomputation from the raw rewards and infos
of the same episodes: an arm that leaves, one that joins, an obstacle that comes within the
influence distance and leaves it, and arms whose values differ."""

from __future__ import annotations

import math

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.benchmark.metrics import METRICS, Metric
from coop_marl.benchmark.rollout import Job, run_episode

SCENARIO = """
name = "metrics4"
robot = "iiwa"
num_arms = 4
dt = 0.02
max_cycles = 60
informed = [0]

[layout]
kind = "circle"
radius = 1.2

[topology]
kind = "edges"
edges = [[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]]

[reference]
kind = "circle"
radius = 0.1
period = 6.0

[gains]
d_safe = 0.05
d_influence = 0.3

[[obstacles]]
shape = "sphere"
size = [0.08]
position = [0.0, 0.0, 0.55]
motion = "circle"
radius = 0.6
period = 2.0

[[events]]
kind = "leave"
step = 15
arm = 1

[[events]]
kind = "join"
step = 30
arm = 3
"""


def _replay(path, policy_name, seed):
    """The episode of Job(policy_name, path, seed) stepped by hand: every step's rewards, infos and
    the number of agents that acted."""
    env = coop_marl.parallel_env(str(path))
    policy = policies.make(policy_name, env, **({"seed": seed} if policy_name == "random" else {}))
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    steps, degrees = [], []
    while env.agents:
        actions = policy(obs)
        obs, rewards, _, _, infos = env.step(actions)
        steps.append((len(actions), rewards, infos))
        degrees.append(sum(len(env.current_neighbors(env.agent_index[a])) for a in infos))
    env.close()
    return steps, degrees


def _expected(steps, degrees, policy_name, d_safe):
    agent_steps = sum(n for n, _, _ in steps)
    infos = [i for _, _, per in steps for i in per.values()]
    last = steps[-1][2]  # truncation: every arm in the system then reports its last step
    qp = policy_name.startswith("qp")
    return {
        "team_return": sum(sum(r.values()) / len(r) for _, r, _ in steps),
        "final_error_mm": 1e3 * sum(i["tracking_error"] for i in last.values()) / len(last),
        "mean_error_mm": 1e3 * sum(sum(i["tracking_error"] for i in per.values()) / len(per) for _, _, per in steps) / len(steps),
        "mean_mu": sum(sum(i["manipulability"] for i in per.values()) / len(per) for _, _, per in steps) / len(steps),
        "min_distance_mm": 1e3 * min(i["min_obstacle_distance"] for i in infos),
        "violations": float(sum(1 for i in infos if i["joint_limit_violation"] or i["velocity_limit_violation"]
                                or i["min_obstacle_distance"] < d_safe)),
        "links": 5.0 if qp else 0.0,  # the graph's edges
        # the QP's arms send every step, one copy per live link; random sends nothing
        "messages": 1.0 if qp else 0.0,
        "bytes": 100.0 * sum(degrees) / agent_steps if qp else 0.0,
        "elastic_rate": sum(i.get("qp_status") == 1 for i in infos) / agent_steps if qp else math.nan,
        "failed_rate": sum(i.get("qp_status") == 2 for i in infos) / agent_steps if qp else math.nan,
    }


@pytest.mark.parametrize("policy_name", ["qp", "random"])
def test_every_metric_equals_its_recomputation_across_a_leave_and_a_join(tmp_path, policy_name):
    path = tmp_path / "metrics4.toml"
    path.write_text(SCENARIO)
    result = run_episode(Job(policy_name, str(path), 3))
    assert result.failed is None, result.failed
    steps, degrees = _replay(path, policy_name, 3)
    # the episode is what the test says it is
    assert [sorted(per) for _, _, per in steps][20] == ["arm_0", "arm_2"]  # arm_1 left, arm_3 not yet there
    assert sorted(steps[-1][2]) == ["arm_0", "arm_2", "arm_3"]
    distances = [i["min_obstacle_distance"] for _, _, per in steps for i in per.values()]
    assert any(math.isinf(d) for d in distances) and any(d < 0.3 for d in distances)  # beyond and within influence
    assert np.ptp([i["tracking_error"] for i in steps[-1][2].values()]) > 1e-4  # arms differ
    expected = _expected(steps, degrees, policy_name, 0.05)
    got = result.metrics
    for key, value in expected.items():
        if math.isnan(value):
            assert math.isnan(got[key]), key
        else:
            assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key
    assert 0 < got["controller_us"] < math.inf
    assert set(got) == set(METRICS)


def test_a_new_metric_is_one_class_and_reaches_every_episode(tmp_path):
    class Steps(Metric):  # the number of env steps
        key, title, fmt, higher_is_better = "steps_taken", "steps", "{:.0f}", None

        def __init__(self):
            self.n = 0

        def step(self, ep, rewards, infos):
            self.n += 1

        def value(self, ep):
            return float(self.n)

    try:
        result = run_episode(Job("zero", "ring4", 0, max_cycles=7))
        assert result.metrics["steps_taken"] == 7.0
    finally:
        METRICS.pop("steps_taken")
