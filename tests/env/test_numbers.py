"""Wrong numbers, not only crashes: obstacle rows where avoidance is forced, the leaderboard's
metrics and ranking on episodes with known answers, and every step's infos and rewards against
values recomputed independently of the env's own code path."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.benchmark import leaderboard, report
from coop_marl.benchmark.metrics import METRICS, column_notes
from coop_marl.benchmark.rollout import EpisodeResult, Job, run_episode
from coop_marl.control.terms import obstacle_inequality
from coop_marl.errors import ScenarioError
from coop_marl.sim import kinematics as K
from coop_marl.task.scenario import Scenario, load_scenario

#: a sphere circling through the ring4 arms' workspace: avoidance is forced every lap
CROSSING = dict(obstacles=[{"shape": "sphere", "size": [0.08], "position": [0.0, 0.0, 0.55], "motion": "circle",
                            "radius": 0.5, "period": 5.0}])


# --- obstacle rows ------------------------------------------------------------------------------
def test_obstacle_rows_are_the_velocity_damper_and_keep_every_distance():
    env = coop_marl.parallel_env("ring4", max_cycles=250, **CROSSING)
    policy = policies.make("qp", env)
    g = env.scenario.gains
    obs, _ = env.reset(seed=0)
    rows = moving_rows = active = 0
    min_dist = math.inf
    while env.agents:
        for a in env.agents:
            view = env.local_view(a)
            ineq = obstacle_inequality(view, g.kappa2, g.d_safe, g.d_influence)
            points = [p for p in view.obstacle_points if p.distance < g.d_influence and np.any(p.normal @ p.jacobian)]
            assert len(ineq) == len(points)
            for row, h, p in zip(ineq.G, ineq.h, points):
                # eq. (3): ḋ = nᵀ(J_c θ̇ − v) ≥ −κ2 (d − d_s)  ⇔  −nᵀJ_c θ̇ ≤ κ2 (d − d_s) − nᵀv
                np.testing.assert_allclose(row, -(p.normal @ p.jacobian), rtol=1e-12, atol=1e-14)
                assert h == pytest.approx(g.kappa2 * (p.distance - g.d_safe) - p.normal @ p.velocity, rel=1e-12, abs=1e-15)
                rows += 1
                moving_rows += abs(p.normal @ p.velocity) > 1e-3
            if len(ineq):
                u, report = policy.controllers[a].command(view)
                assert report.status in ("optimal", "elastic")  # elastic relaxes the equality only
                assert np.all(ineq.G @ u <= ineq.h + 1e-7)
                active += np.any(ineq.G @ u > ineq.h - 1e-6)  # the damper is what bends the motion
        obs, _, _, _, infos = env.step(policy(obs))
        min_dist = min(min_dist, *(i["min_obstacle_distance"] for i in infos.values()))
    assert rows > 100 and moving_rows > 50 and active > 10, (rows, moving_rows, active)
    assert g.d_safe <= min_dist < g.d_safe + 0.05  # forced close, never inside d_s


def test_without_the_obstacle_rows_the_same_episode_intrudes():
    """The check above is not vacuous: the QP with the rows switched off goes inside d_s."""
    env = coop_marl.parallel_env("ring4", max_cycles=250, **CROSSING)
    policy = policies.make("qp", env, d_influence=1e-6 + env.scenario.gains.d_safe)  # no point within reach of a row
    obs, _ = env.reset(seed=0)
    min_dist = math.inf
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        min_dist = min(min_dist, *(i["min_obstacle_distance"] for i in infos.values()))
    assert min_dist < env.scenario.gains.d_safe


# --- leaderboard metrics and ranking ------------------------------------------------------------
class _Overspeed(policies.Policy):
    """arm_0 commands twice its velocity limit for the first five steps; every arm else holds still."""

    def __init__(self, env):
        super().__init__(env)
        self.k = 0

    def __call__(self, observations):
        base = self.env.unwrapped
        out = {a: np.zeros(base.robot.dof) for a in self.env.agents}
        if self.k < 5:
            out["arm_0"] = 2.0 * base.robot.velocity_array
        self.k += 1
        return out


def test_the_episode_counts_every_violating_agent_step():
    policies.register("overspeed", _Overspeed)
    try:
        result = run_episode(Job("overspeed", "ring4", 0, max_cycles=20))
    finally:
        policies.POLICIES.pop("overspeed")
    assert result.failed is None
    assert result.metrics["violations"] == 5.0
    assert result.metrics["links"] == 4.0 and len(result.error_curve) == 20


def _result(policy, seed, ret, violations=0.0, failed=None):
    metrics = {m: 1.0 for m in METRICS}
    metrics.update(team_return=ret, violations=violations)
    return EpisodeResult(Job(policy, "ring4", seed), {} if failed else metrics, [1e-3, 1e-3], [0.1, 0.1], failed)


def test_the_table_ranks_by_team_return_with_ties_in_the_given_order(tmp_path):
    results = [
        _result("a", 0, -1.0, 2), _result("a", 1, -3.0, 4),  # mean −2
        _result("b", 0, -10.0), _result("b", 1, -10.0),       # mean −10
        _result("c", 0, -2.0), _result("c", 1, -2.0),         # mean −2: ties with a, listed after it
        _result("d", 0, 0.0, failed="RuntimeError: boom"), _result("d", 1, 0.0),
        _result("e", 0, -0.5), _result("e", 1, -0.5),         # the best
    ]
    report.write_markdown(results, ["ring4"], ["a", "b", "c", "d", "e"], tmp_path, rank_by="team_return")
    rows = [line for line in (tmp_path / "leaderboard.md").read_text().splitlines() if line.startswith("| ") and "policy" not in line]
    ranked = [(r.split("|")[1].strip(), r.split("|")[2].strip()) for r in rows]
    assert ranked == [("1", "e"), ("2", "a"), ("3", "c"), ("4", "b"), ("–", "d")]
    cols = ["rank", "policy", "trained on", "score", *[m.title for m in METRICS.values()]]
    a_row = dict(zip(cols, [c.strip() for c in rows[1].split("|")[1:-1]]))
    assert a_row["team return"].startswith("-2.0") and a_row["violations"].startswith("3")


def test_the_summary_bars_are_each_rows_mean_final_error_floored_for_the_log_axis():
    def res(policy, scenario, err, failed=None):
        metrics = {m: 1.0 for m in METRICS} | {"final_error_mm": err}
        return EpisodeResult(Job(policy, scenario, 0), {} if failed else metrics, [1e-3], [0.1], failed)

    results = [res("a", "ring4", 2.0), res("a", "ring4", 4.0), res("a", "star6", 0.0),
               res("b", "ring4", 30.0), res("b", "star6", 5.0), res("b", "star6", 99.0, failed="boom"),
               res("c", "star6", 7.0, failed="boom")]
    x, width = report.bar_layout(2, 3)  # two scenarios, three policies
    assert width == pytest.approx(0.8 / 3)
    np.testing.assert_allclose(x, [[0.0, 1.0], [width, 1.0 + width], [2 * width, 1.0 + 2 * width]])  # side by side, in order
    heights = report.summary_heights(results, ["ring4", "star6"], ["a", "b", "c"])
    np.testing.assert_array_equal(heights[:2], [[3.0, 1e-6], [30.0, 5.0]])  # means; a zero floored; failed left out
    assert np.isnan(heights[2]).all()  # no episode: no bar


def test_the_scenario_plot_curves_are_the_rows_mean_over_its_episodes_cut_to_the_shortest():
    def res(policy, scenario, err, mu, failed=None):
        return EpisodeResult(Job(policy, scenario, 0), {}, err, mu, failed, dt=0.5)

    results = [res("a", "ring4", [4.0, 0.0, 5.0], [1.0, 1.0, 1.0]), res("a", "ring4", [2.0, 0.0], [3.0, 5.0]),
               res("a", "star6", [9.0, 9.0], [9.0, 9.0]), res("b", "ring4", [7.0, 7.0], [7.0, 7.0]),
               res("a", "ring4", [100.0, 100.0], [100.0, 100.0], failed="boom")]
    t, err, mu = report.mean_curves(results, "ring4", "a")
    np.testing.assert_array_equal(t, [0.5, 1.0])
    np.testing.assert_array_equal(err, [3.0, 1e-9])  # a zero error floored for the log axis
    np.testing.assert_array_equal(mu, [2.0, 3.0])
    assert report.mean_curves(results, "star6", "b") is None


def test_each_episode_of_a_seed_has_its_own_seed_and_training_seeds_cycle():
    jobs = leaderboard.episode_jobs([("qp", None), ("residual_ppo", "r0,r1")], ["qp", "residual_ppo=r0,r1"],
                                    ["ring4"], [0, 1, 2], episodes=2, max_cycles=30)
    qp = [(j.seed, j.checkpoint) for j in jobs if j.policy == "qp"]
    assert qp == [(0, None), (100_000, None), (1, None), (100_001, None), (2, None), (100_002, None)]
    learned = [(j.seed, j.checkpoint, j.row) for j in jobs if j.policy == "residual_ppo"]
    assert [c for _, c, _ in learned] == ["r0", "r0", "r1", "r1", "r0", "r0"]  # evaluation seed k on run k mod 2
    assert {r for _, _, r in learned} == {"residual_ppo=r0,r1"} and all(j.max_cycles == 30 for j in jobs)


def test_a_failed_row_shows_its_first_failure(tmp_path):
    results = [_result("a", 0, -1.0), _result("b", 0, 0.0, failed="RuntimeError: first"), _result("b", 1, 0.0, failed="ValueError: second")]
    report.write_markdown(results, ["ring4"], ["a", "b"], tmp_path)
    row = next(line for line in (tmp_path / "leaderboard.md").read_text().splitlines() if line.startswith("| – | b |"))
    assert "failed: RuntimeError: first" in row and "second" not in row
    header = next(line for line in (tmp_path / "leaderboard.md").read_text().splitlines() if line.startswith("| rank |"))
    assert row.count("|") == header.count("|")  # as many cells as the header: the table stays a table


def test_the_table_states_the_episode_cap_only_when_every_episode_had_the_same_one(tmp_path):
    def res(cap):
        metrics = {m: 1.0 for m in METRICS}
        return EpisodeResult(Job("qp", "ring4", 0, max_cycles=cap), metrics, [1e-3], [0.1])

    report.write_markdown([res(20), res(20)], ["ring4"], ["qp"], tmp_path)
    assert "episodes capped at 20 steps" in (tmp_path / "leaderboard.md").read_text()
    report.write_markdown([res(20), res(30)], ["ring4"], ["qp"], tmp_path)
    text = (tmp_path / "leaderboard.md").read_text()
    assert "capped" not in text and "each scenario's full episode length" in text


def test_the_trained_on_cell_names_the_scenario_or_counts_the_others():
    assert report._trained_cell((), "ring4") == "–"
    assert report._trained_cell(("ring4",), "ring4") == "this scenario"
    assert report._trained_cell(("star6",), "ring4") == "star6"
    assert report._trained_cell(("ring4", "star6", "grid9"), "ring4") == "this + star6 and grid9"
    assert report._trained_cell(("star6", "grid9"), "ring4") == "star6 and grid9"


def test_the_all_to_all_baseline_counts_every_pair_as_a_link():
    central = run_episode(Job("qp_central", "ring4", 0, max_cycles=3))
    local = run_episode(Job("qp", "star6", 0, max_cycles=3))
    assert central.failed is None and central.metrics["links"] == 6.0  # 4 arms: 4·3/2 pairs
    assert local.metrics["links"] == 5.0  # the star's own edges


# --- infos and rewards at every step --------------------------------------------------------------
@pytest.mark.parametrize("form", ["linear", "log"])
def test_infos_and_rewards_equal_an_independent_recomputation(form):
    w = dict(w_error=1.3, w_manipulability=0.7, w_effort=0.05, w_limit=2.0, w_intrusion=3.0, w_collision=5.0)
    scale = 2e-3  # [m] of the log error term
    reward = {**w, "error_form": form, "error_scale": scale}
    env = coop_marl.parallel_env("ring4", max_cycles=200, reward=reward, gains={"d_safe": 0.06, "d_influence": 0.3}, **CROSSING)
    s, robot = env.scenario, env.robot
    obs, infos = env.reset(seed=7)
    rng = np.random.default_rng(7)
    vmax = robot.velocity_array
    centre, radius, omega = env.reference.center, s.reference.radius, 2 * np.pi / s.reference.period
    _, _, tool = K.forward(robot.chain, env.bases, env.world.q)
    for i, a in enumerate(env.possible_agents):  # at reset the reference is r_d(0)
        r0 = centre + radius * np.array([1.0, 0.0, 0.0])
        assert infos[a]["tracking_error"] == pytest.approx(np.linalg.norm(tool[i] - env.offsets[i] - r0), abs=1e-9)
    seen = {"intrusion": 0, "velocity": 0, "collision": 0}
    for k in range(1, s.max_cycles + 1):
        actions = {a: 0.15 * rng.uniform(-1, 1, robot.dof) * vmax for a in env.agents}
        if k % 7 == 0:
            actions["arm_1"] = 1.5 * vmax  # beyond the limit: clipped, reported, penalised
        q_before = env.world.q.copy()
        obs, rewards, _, _, infos = env.step(actions)
        t = k * s.dt
        r_d = centre + radius * np.array([np.cos(omega * t), np.sin(omega * t), 0.0])
        _, axes, tool = K.forward(robot.chain, env.bases, env.world.q)
        for i, a in enumerate(env.possible_agents):
            info = infos[a]
            err = np.linalg.norm(tool[i] - env.offsets[i] - r_d)
            assert info["tracking_error"] == pytest.approx(err, abs=1e-9), (k, a)
            frames, _, _ = K.forward(robot.chain, env.bases[i : i + 1], env.world.q[i : i + 1])
            J = K.jacobian(axes[i : i + 1], frames[:, :, :3, 3], tool[i : i + 1])[0]
            mu = math.sqrt(np.linalg.det(J @ J.T))
            assert info["manipulability"] == pytest.approx(mu, rel=1e-9)
            u = (env.world.q[i] - q_before[i]) / s.dt  # what the kinematic world applied
            if not info["joint_limit_violation"]:  # else a joint stopped at its limit
                np.testing.assert_allclose(u, np.clip(actions[a], -vmax, vmax), atol=1e-9)
            over = bool(np.any(np.abs(actions[a]) > vmax))
            assert info["velocity_limit_violation"] == over
            d = info["min_obstacle_distance"]
            intrusion = max((s.gains.d_safe - d) / s.gains.d_safe, 0.0)
            collision = d <= 0.0
            assert info["collision"] == collision
            # the safe-RL cost (Safety-Gymnasium convention): one per constraint broken this step
            assert info["cost"] == info["joint_limit_violation"] + over + (d < s.gains.d_safe)
            assert all(isinstance(v, (bool, int, float)) for v in info.values())  # numeric infos (TorchRL)
            term = err if form == "linear" else math.log(1.0 + err / scale)
            expected = (-w["w_error"] * term + w["w_manipulability"] * mu - w["w_effort"] * float(u @ u)
                        - w["w_limit"] * (info["joint_limit_violation"] + over) - w["w_intrusion"] * intrusion
                        - w["w_collision"] * collision)
            assert rewards[a] == pytest.approx(expected, rel=1e-9, abs=1e-12), (k, a)
            seen["intrusion"] += intrusion > 0
            seen["velocity"] += over
            seen["collision"] += collision
    assert seen["intrusion"] > 10 and seen["velocity"] > 10, seen  # every penalty's sign was exercised


def test_intervals_respect_the_quantity_bounds():
    mean, lo, hi = report.interval([0.0, 0.0, 6.0])  # a count: never below zero
    assert mean == 2.0 and 0.0 <= lo <= mean <= hi <= 6.0 and lo < hi
    assert report.interval([3.0, 3.0]) == (3.0, 3.0, 3.0)
    mean, lo, hi = report.interval([6.0, 0.0, 0.0])  # the first value the largest: still an interval
    assert mean == 2.0 and 0.0 <= lo < mean < hi <= 6.0
    mean, lo, hi = report.interval([1.0, 3.0])  # two values: an interval too
    assert mean == 2.0 and 1.0 <= lo < mean < hi <= 3.0
    assert report._fmt("violations", *report.interval([0.0, 0.0, 6.0])).startswith("2 [0, ")


def test_one_policy_with_two_checkpoints_gets_two_rows():
    rows = leaderboard._row_names([("qp", None), ("residual_ppo", "runs/a_s0"), ("residual_ppo", "runs/b_s0"), ("ppo", "runs/c")])
    assert rows == ["qp", "residual_ppo:a_s0", "residual_ppo:b_s0", "ppo"]
    same_run_name = [("m", "sweep/A/run_s0,sweep/A/run_s1"), ("m", "sweep/B/run_s0/"), ("m", "other/x/B/r")]
    assert leaderboard._row_names(same_run_name) == ["m:A/run_s0", "m:B/run_s0", "m:r"]  # the parents that tell them apart
    labelled = leaderboard._row_names([("m", "a/r_s0"), ("m", "b/r_s0"), ("q", None)], [None, "tier", None])
    assert labelled == ["m", "m:tier", "q"]  # a labelled row takes its label, and leaves the other its plain name


def test_the_projection_feasibility_check_is_the_box_and_the_rows():
    from coop_marl.control.projection import feasible

    rng = np.random.default_rng(0)
    agree = {True: 0, False: 0}
    for _ in range(400):
        m, k = 7, int(rng.integers(0, 4))
        u, lo, hi = 0.4 * rng.normal(size=m), -np.abs(rng.normal(size=m)) - 0.5, np.abs(rng.normal(size=m)) + 0.5
        G, h = rng.normal(size=(k, m)), rng.normal(size=k) + 1.0
        want = bool(np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9) and np.all(G @ u <= h + 1e-9))
        assert feasible(u, lo, hi, G, h, 1e-9) == want
        agree[want] += 1
    assert min(agree.values()) > 40  # both answers exercised


def test_sensor_noise_has_the_documented_spread_on_angles_and_velocities():
    sigma = 0.002
    env = coop_marl.parallel_env("ring4", physics="dynamic", dynamics={"sensor_noise": sigma}, max_cycles=60)
    lay = env.obs_layout
    obs, _ = env.reset(seed=3)
    dq_err, q_err = [], []
    while env.agents:
        obs, *_ = env.step({a: np.zeros(env.robot.dof) for a in env.agents})
        rows = np.array([obs[a] for a in env.possible_agents], dtype=float)
        q_err.append(rows[:, lay["q"]] - env.world.q)
        dq_err.append(rows[:, lay["dq"]] - env.world.dq)
    q_err, dq_err = np.concatenate(q_err).ravel(), np.concatenate(dq_err).ravel()  # 60 steps × 4 arms × 7 joints
    dt = env.scenario.dt
    assert abs(q_err.mean()) < 0.1 * sigma and q_err.std() == pytest.approx(sigma, rel=0.1)
    assert abs(dq_err.mean()) < 0.1 * sigma / dt and dq_err.std() == pytest.approx(sigma / dt, rel=0.1)
    env.close()


def test_controller_time_is_the_policy_calls_time_per_agent_step(monkeypatch):
    from coop_marl.benchmark import rollout

    class Clock:  # each reading 123 µs after the last: every policy call takes 123 µs
        now = 0.0

        @classmethod
        def perf_counter(cls):
            cls.now += 123e-6
            return cls.now

    monkeypatch.setattr(rollout, "time", Clock)
    result = run_episode(Job("zero", "ring4", 0, max_cycles=10))
    assert result.failed is None
    assert result.metrics["controller_us"] == pytest.approx(123.0 * 10 / 40, rel=1e-9)  # 10 calls over 40 agent-steps


def test_dynamic_mode_reports_a_joint_limit_violation_exactly_when_an_angle_is_beyond_its_limit():
    env = coop_marl.parallel_env("ring4", physics="dynamic", max_cycles=150)
    lower, upper, tol = env.robot.lower_array, env.robot.upper_array, 1e-9
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    seen = {True: 0, False: 0}
    while env.agents:
        if rng.random() < 0.1:  # PyBullet keeps its limits: put a joint past one now and then
            q, k = env.world.q.copy(), rng.integers(7)
            q[rng.integers(len(q)), k] = (lower[k] - 0.05) if rng.random() < 0.5 else (upper[k] + 0.05)
            env.world.set_joint_state(q, env.world.dq)
        push = rng.choice([-1.0, 1.0], size=7)  # drive joints into their limits now and then
        actions = {a: (push if rng.random() < 0.5 else rng.uniform(-1, 1, 7)) * env.robot.velocity_array for a in env.agents}
        _, _, _, _, infos = env.step(actions)
        for i, a in enumerate(env.possible_agents):
            q = env.world.q[i]
            beyond = bool(np.any(q < lower - tol) or np.any(q > upper + tol))
            assert infos[a]["joint_limit_violation"] == beyond, (a, q - lower, upper - q)
            seen[beyond] += 1
    assert seen[False] > 0 and seen[True] > 0, seen
    env.close()


def test_scenarios_resolve_by_name_or_tag_and_an_unknown_one_is_named():
    from coop_marl.task.scenario import list_scenarios

    assert leaderboard.resolve_scenarios(None, quick=True) == list_scenarios("quick")
    assert leaderboard.resolve_scenarios(["ring4", "large"], quick=False) == ["ring4", *list_scenarios("large")]
    assert len(list_scenarios("large")) > 0
    with pytest.raises(coop_marl.CoopMarlError, match="'nonsense' is neither a bundled scenario, an existing file nor a tag"):
        leaderboard.resolve_scenarios(["nonsense"], quick=False)


def test_a_scenario_named_twice_runs_once_and_two_of_one_name_are_refused(tmp_path, capsys):
    """Before, ``--scenarios quick ring4`` ran ring4's episodes twice and counted them twice in the
    aggregates, and two files of one name shared the board's rows."""
    from coop_marl.task.scenario import list_scenarios, scenario_dir

    quick = list_scenarios("quick")
    assert "ring4" in quick
    assert leaderboard.resolve_scenarios(["quick", "ring4"], quick=False) == quick
    assert "ring4 is ring4 again; it runs once" in capsys.readouterr().err
    text = (Path(scenario_dir()) / "ring4.toml").read_text()
    (tmp_path / "same.toml").write_text(text)
    assert leaderboard.resolve_scenarios(["ring4", str(tmp_path / "same.toml"), "star6"], quick=False) == ["ring4", "star6"]
    assert "same.toml is ring4 again" in capsys.readouterr().err
    (tmp_path / "other.toml").write_text(text.replace("max_cycles = 500", "max_cycles = 77"))
    assert "max_cycles = 77" in (tmp_path / "other.toml").read_text()
    with pytest.raises(coop_marl.CoopMarlError, match=r"other.toml: its name 'ring4' is ring4's too, with other values"):
        leaderboard.resolve_scenarios(["ring4", str(tmp_path / "other.toml")], quick=False)
    renamed = text.replace('name = "ring4"', 'name = "ring4b"')
    assert renamed != text
    (tmp_path / "renamed.toml").write_text(renamed)
    assert leaderboard.resolve_scenarios(["ring4", str(tmp_path / "renamed.toml")], quick=False) == ["ring4", str(tmp_path / "renamed.toml")]


def test_a_violation_is_a_limit_broken_or_a_distance_below_d_safe():
    """The step record's cost counts each broken constraint once, and the metrics count an agent-step
    as a violation exactly when it is above 0 (``d_safe`` itself is safe)."""
    from types import SimpleNamespace

    from coop_marl.benchmark.metrics import is_violation
    from coop_marl.views.step import StepRecord

    d = np.array([0.2, 0.1, 0.05, 0.0, 0.2, 0.2, 0.05])
    jv = np.array([False, False, False, False, True, False, True])
    vv = np.array([False, False, False, False, False, True, True])
    n = len(d)
    snap = SimpleNamespace(tracking_error=np.zeros(n), true=SimpleNamespace(manipulability=np.zeros(n)), min_distance=d,
                           sent=np.ones(n, dtype=bool), link_messages=np.full(n, 2), message_bytes=96, collided=None)
    infos = StepRecord.of(snap, 0.1, jv, vv, d <= 0.0).infos([f"arm_{i}" for i in range(n)])
    assert [infos[f"arm_{i}"]["cost"] for i in range(n)] == [0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 3.0]
    assert [is_violation(infos[f"arm_{i}"]) for i in range(n)] == [False, False, True, True, True, True, True]
    assert infos["arm_0"]["bytes_sent"] == 192 and infos["arm_0"]["messages_sent"] == 1


def test_plots_are_written_again_into_an_existing_folder(tmp_path):
    results = [_result("a", 0, -1.0), _result("b", 0, -2.0)]
    for _ in range(2):  # a second run into the same --out replaces the plots
        report.write_plots(results, ["ring4"], ["a", "b"], tmp_path)
    assert (tmp_path / "plots" / "ring4.png").stat().st_size > 1000


def test_checking_policies_refuses_a_pickle_checkpoint_unless_told_to_trust_it(tmp_path):
    from coop_marl.errors import PolicyError

    fake = tmp_path / "model.zip"  # any SB3 zip is a pickle; this one is not even a zip
    fake.write_bytes(b"not a zip")
    with pytest.raises(PolicyError, match=r"is a pickle.*--trust-checkpoint"):
        leaderboard.check_policies([("residual_ppo", str(fake))], ["ring4"])


def test_the_leaderboard_file_of_known_episodes_is_exactly_the_expected_tables(tmp_path):
    """Every cell of a small board: formats, ranks, trained-on cells, the training sets, the
    transfer section (a learned row on a scenario it was not trained on, beside its base)."""
    def ep(policy, scenario, seed, **values):
        metrics = dict(team_return=-14.0, final_error_mm=33.0, mean_error_mm=12.34, mean_mu=0.14263, min_distance_mm=math.inf,
                       violations=2.0, links=4.0, messages=1.0, bytes=200.0, collided=0.0, controller_us=180.3, elastic_rate=0.015,
                       failed_rate=0.0, success=1.0, time_to_formation=2.5, time_in_formation=0.8) | values
        return EpisodeResult(Job(policy, scenario, seed, max_cycles=50), metrics, [1e-3], [0.1])

    results = [ep(p, sc, s, **v) for s in (0, 1) for p, sc, v in [
        ("qp", "ring4", {}), ("residual_ppo", "ring4", dict(team_return=-3.0, final_error_mm=4.1, links=0.0)),
        ("qp", "star6", dict(team_return=-12.0, final_error_mm=28.0, min_distance_mm=91.6)),
        ("residual_ppo", "star6", dict(team_return=-15.5, final_error_mm=40.0, violations=0.0)),
    ]]
    trained = {"residual_ppo": {"ring4": ("ring4",), "star6": ("ring4",)}}
    report.write_markdown(results, ["ring4", "star6"], ["qp", "residual_ppo"], tmp_path, trained, rank_by="team_return")
    text = (tmp_path / "leaderboard.md").read_text()
    head = "| rank | policy | trained on | score | " + " | ".join(m.title for m in METRICS.values()) + " |"
    rule = "|---:|---|---|---:|" + "---:|" * len(METRICS)
    need = ("the normalised score and its aggregates need the anchor rows zero (score 0) and qp_observer (score 100) on every "
            "scenario they cover")
    notes = f"score: – here, {need}; {column_notes()}"
    assert text.startswith("# coop_marl leaderboard\n\nMean over n = 2 episodes per cell (seeds 0, 1; episodes capped at 50 steps)")
    aggregates = ["## Aggregates over scenarios and seeds", "", f"None. No normalised score where the anchors are missing: {need}; "
                  "this board has them on no scenario (add zero and qp_observer to --policies).", ""]
    ring4 = ["## ring4", "", "Network: ring graph of 4 arms, 4 links, informed arm_0; channel: ideal.", "", head, rule,
             "| 1 | residual_ppo | this scenario | – | -3.0 | 4.1 | 12.3 | 0.1426 | ∞ | 2 | 0 | 1.000 | 200 | 0.000 | 180.3 | 1.5% | 0.0% | 100% | 2.50 | 80% |",
             "| 2 | qp | – | – | -14.0 | 33 | 12.3 | 0.1426 | ∞ | 2 | 4 | 1.000 | 200 | 0.000 | 180.3 | 1.5% | 0.0% | 100% | 2.50 | 80% |", "", notes, ""]
    star6 = ["## star6", "", "Network: star graph of 6 arms, 5 links, informed arm_1, arm_4; channel: ideal.", "", head, rule,
             "| 1 | qp | – | – | -12.0 | 28 | 12.3 | 0.1426 | 92 | 2 | 4 | 1.000 | 200 | 0.000 | 180.3 | 1.5% | 0.0% | 100% | 2.50 | 80% |",
             "| 2 | residual_ppo | ring4 | – | -15.5 | 40 | 12.3 | 0.1426 | ∞ | 0 | 4 | 1.000 | 200 | 0.000 | 180.3 | 1.5% | 0.0% | 100% | 2.50 | 80% |", "",
             notes, ""]
    rest = ["Learned policies' training sets: residual_ppo: ring4.", "",
            "## Transfer: learned policies on scenarios they were not trained on", "",
            "| scenario | policy | trained on | final error [mm] | its base's final error [mm] | base | team return | violations |",
            "|---|---|---|---:|---:|---|---:|---:|", "| star6 | residual_ppo | ring4 | 40 | 28 | qp | -15.5 | 0 |", ""]
    body = text.split("\n")[4:]
    assert body == aggregates + ring4 + star6 + rest


def test_the_log_error_term_resolves_what_the_linear_one_cannot_and_keeps_old_digests():
    linear = load_scenario("ring4")
    log = linear.with_overrides(error_form="log", w_error=0.01)
    # a linear scenario's digest is the one the version-3 zoo recorded for ring4, before the option existed
    assert linear.digest() == "55c22d57f725d860"
    assert "error_form" not in linear.to_dict()["reward"]
    assert log.digest() != linear.digest() and log.to_dict()["reward"]["error_form"] == "log"
    assert Scenario.from_dict(log.to_dict()) == log  # the log form round-trips
    with pytest.raises(ScenarioError, match=r"reward.error_scale = 0.0 must be > 0"):
        linear.with_overrides(error_scale=0.0)
