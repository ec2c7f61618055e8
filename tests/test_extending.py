"""docs/extending.md: each worked example, run as written, does what the page says."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.control.batch import batch_unavailable
from coop_marl.control.controller import QP_STATUS, DistributedQP
from coop_marl.control.projection import Projection
from coop_marl.control.terms import TERMS, configured_terms
from coop_marl.specs import GainSpec

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def example(name: str) -> dict:
    """Run the page's code block marked ``<!-- example: name -->``; its namespace."""
    m = re.search(rf"<!-- example: {name} -->\s*```python\n(.*?)```", PAGE.read_text(encoding="utf-8"), re.S)
    assert m, f"no example {name!r} in {PAGE}"
    namespace: dict = {"__name__": f"extending_{name}"}
    exec(compile(m.group(1), f"{PAGE}:{name}", "exec"), namespace)
    return namespace


@dataclasses.dataclass(frozen=True)
class _Gains(GainSpec):  # GainSpec with the example's field, as the page tells a contributor to add it
    ee_speed_max: float = 0.0


def test_the_term_example_is_stacked_by_the_controller_and_the_projection():
    ns = example("term")
    try:
        assert TERMS["tool_speed"] is ns["ToolSpeed"]
        assert "tool_speed" not in [t.name for t in configured_terms(GainSpec())]  # off unless its gain is set
        env = coop_marl.parallel_env("ring4", max_cycles=5)
        obs, _ = env.reset(seed=0)
        base = env.scenario.gains
        gains = _Gains(**dataclasses.asdict(base), ee_speed_max=0.005)
        assert [t.name for t in configured_terms(gains)][-1] == "tool_speed"
        view = env.local_view("arm_1")
        free = DistributedQP(base).command(view)[0]
        assert np.abs(view.jacobian @ free).max() > 0.005  # the cap binds here
        capped, report = DistributedQP(gains).command(view)
        assert np.abs(view.jacobian @ capped).max() <= 0.005 + 1e-9
        assert report.status == "elastic" and QP_STATUS.index(report.status) == 1  # consensus asks for more than the cap
        pi = Projection(gains)
        assert "tool_speed" in [t.name for t in pi.terms]
        # the compiled pass implements the bundled terms only: with this one, the per-arm path stands
        assert pi.batch is None and Projection(base).batch is not None
        assert "bundled four" in batch_unavailable(configured_terms(gains), "daqp", None, {})
        u = pi(view, free).u
        assert pi(view, free).moved and np.abs(view.jacobian @ u).max() <= 0.005 + 1e-9
        env.close()
    finally:
        TERMS.pop("tool_speed", None)


def test_the_algorithm_example_trains_saves_and_evaluates(tmp_path):
    from coop_marl.learning.algorithms import ALGORITHMS
    from coop_marl.learning.train import HYPERPARAMS, RunSpec, train

    ns = example("algorithm")
    try:
        assert ALGORITHMS["residual_a2c_example"].base == "qp"
        hp = tmp_path / "hp.toml"
        section = re.search(r"\[residual_a2c_observer\]\n(.*?)\n\n", HYPERPARAMS.read_text(encoding="utf-8"), re.S).group(1)
        section = "\n".join(line for line in section.splitlines() if not line.startswith("ent_coef"))
        hp.write_text(f"version = 1\n[residual_a2c_example]\n{section}\n")
        spec = RunSpec.make("residual_a2c_example", ["ring4"], seed=0, hyperparams=hp, total_steps=256, num_envs=1, workers=0,
                            n_steps=8, save_every=10**9)
        run = train(spec, tmp_path / "runs", progress=False, learn_threads=1)
        assert (run / "policy.json").is_file() and (run / "model.zip").is_file()
        env = coop_marl.parallel_env("ring4", max_cycles=3)
        obs, _ = env.reset(seed=0)
        policy = policies.make("residual_a2c_example", env, path=run)
        assert sorted(policy(obs)) == sorted(env.agents)
        env.close()
    finally:
        ALGORITHMS.pop("residual_a2c_example", None)
    assert ns["register"] is not None


def test_the_metric_example_reaches_the_board(tmp_path):
    from coop_marl.benchmark.leaderboard import run_leaderboard
    from coop_marl.benchmark.metrics import METRICS

    example("metric")
    try:
        results = run_leaderboard(["ring4"], ["qp"], [0], tmp_path, max_cycles=20, progress=False, rank_by="peak_error_mm")
        env = coop_marl.parallel_env("ring4", max_cycles=20)
        policy = policies.make("qp", env)
        obs, _ = env.reset(seed=0)
        peak = 0.0
        while env.agents:
            obs, _, _, _, infos = env.step(policy(obs))
            peak = max(peak, *(i["tracking_error"] for i in infos.values()))
        assert results[0].metrics["peak_error_mm"] == pytest.approx(1e3 * peak, rel=1e-12)
        text = (tmp_path / "leaderboard.md").read_text(encoding="utf-8")
        assert "peak error [mm]" in text and "ranked by peak error [mm] (lower is better)" in text
    finally:
        METRICS.pop("peak_error_mm", None)


@pytest.mark.slow
def test_the_robot_example_runs_in_the_default_board_with_its_learned_rows_skipped(tmp_path):
    from coop_marl.benchmark.leaderboard import default_policies, run_leaderboard
    from coop_marl.sim.robots import ROBOTS

    ns = example("robot")
    try:
        assert ROBOTS["iiwa_slow"] is ns["SLOW_IIWA"]
        path = tmp_path / "slow4.toml"
        path.write_text('name = "slow4"\nrobot = "iiwa_slow"\nnum_arms = 4\nmax_cycles = 4\n')
        env = coop_marl.parallel_env(str(path))
        assert np.allclose(env.action_space("arm_0").high, np.array(ns["IIWA"].velocity_limits) / 2)
        env.close()
        board = default_policies()
        learned = [p for p in board if policies.is_learned(p)]
        assert learned, "the default board has learned rows"
        run_leaderboard([str(path)], list(board), [0], tmp_path / "out", progress=False, skip_missing_zoo=True)
        text = (tmp_path / "out" / "leaderboard.md").read_text(encoding="utf-8")
        section = text.split("\n## slow4")[1]  # the scenario's table (the aggregates' tables come before it)
        table = [line.split("|")[2].strip().removesuffix(" (privileged)") for line in section.splitlines()
                 if line.startswith("| ") and "rank" not in line]
        assert set(table) == set(board) - set(learned)
        for name in learned:
            assert f"{name} (the model zoo has no {name} checkpoint for the iiwa_slow" in text
        meta = json.loads((tmp_path / "out" / "results.json").read_text(encoding="utf-8"))["meta"]
        assert sorted(s["policy"] for s in meta["skipped"]) == sorted(learned)
    finally:
        ROBOTS.pop("iiwa_slow", None)


def test_the_send_rule_example_sends_on_every_third_step_and_the_ages_show_it():
    ns = example("send_rule")
    env = ns["env"]
    assert ns["sent"] == 4 * 10  # 30 steps, four arms, steps 3, 6, …, 30
    assert env.unwrapped.protocol.send.name == "every third step"
    assert max(env.unwrapped.local_view("arm_0").neighbor_ages.values()) == 0  # step 30 was a sending step
