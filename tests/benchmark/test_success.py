"""Success as a record (in formation within a tolerance over the episode's last seconds), and the
privileged row: the ceiling of the scale, what it sees, that it beats the reference where the
channel hides the reference, and how the board treats it (marked, not ranked, headroom)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.benchmark import aggregate
from coop_marl.benchmark.metrics import formation, in_formation
from coop_marl.benchmark.rollout import Job, run_episode
from coop_marl.errors import ScenarioError
from coop_marl.task.scenario import load_scenario

DT = 0.02


def test_success_at_the_tolerance_edge():
    """An arm exactly at the tolerance is in formation; one ulp above is not."""
    tol = 1e-3
    worst = np.full(200, 5e-4)
    worst[:50] = 0.02  # converging
    worst[150] = tol  # on the edge, inside the 2 s window of the last 100 steps
    ok, ttf, share = formation(worst, DT, tol, 2.0)
    assert ok == 1.0 and ttf == pytest.approx(51 * DT) and share == pytest.approx(150 / 200)
    worst[150] = np.nextafter(tol, 1.0)
    ok, ttf, share = formation(worst, DT, tol, 2.0)
    assert ok == 0.0  # out of formation for one step of the window
    assert ttf == pytest.approx(152 * DT)  # in formation from step 152 (index 151) to the end
    assert share == pytest.approx(149 / 200)
    assert in_formation([tol, np.nextafter(tol, 1.0)], tol).tolist() == [True, False]


def test_success_needs_the_window_only_and_nothing_broken():
    worst = np.full(200, 5e-4)
    worst[99] = 0.5  # step 100: just before the window of the last 100 steps
    assert formation(worst, DT, 1e-3, 2.0)[0] == 1.0
    assert formation(worst, DT, 1e-3, 2.02)[0] == 0.0  # a window one step longer holds it
    assert formation(worst, DT, 1e-3, 2.0, broke=True)[0] == 0.0  # a violation or a contact
    assert formation(worst, DT, 1e-3, 100.0)[0] == 0.0  # a window beyond the episode: the whole episode


def test_time_to_formation_exact_on_a_constructed_case():
    worst = np.array([0.5, 0.0, 0.5, 0.0009, 0.0002, 0.001, 0.0])  # in formation from step 4 (t = 0.08 s) on
    ok, ttf, share = formation(worst, DT, 1e-3, 0.06)
    assert ttf == 4 * DT and share == pytest.approx(5 / 7) and ok == 1.0
    assert formation(worst[:3], DT, 1e-3, 1.0)[1] == math.inf  # out of formation at the end
    assert formation(np.zeros(3), DT, 1e-3, 1.0)[1] == DT  # from the first step
    assert all(math.isnan(v) for v in formation([], DT, 1e-3, 1.0))


def test_the_records_of_an_episode_equal_their_recomputation():
    """ring4 with the reference's QP: every step's largest error of the live arms by hand."""
    env = coop_marl.parallel_env("ring4", max_cycles=260)
    policy = policies.make("qp_observer", env)
    obs, _ = env.reset(seed=0)
    worst = []
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
        worst.append(max(i["tracking_error"] for i in infos.values()))
    env.close()
    worst = np.array(worst)
    inside = worst <= 1e-3
    first = next(k for k in range(len(inside)) if inside[k:].all())
    got = run_episode(Job("qp_observer", "ring4", 0, max_cycles=260)).metrics
    assert got["success"] == float(inside[-100:].all()) == 1.0
    assert got["time_to_formation"] == pytest.approx((first + 1) * DT) and 1.0 < got["time_to_formation"] < 3.0
    assert got["time_in_formation"] == pytest.approx(inside.mean())


def test_the_success_table_is_validated_and_keeps_the_digests(tmp_path):
    ring4 = load_scenario("ring4")
    assert ring4.success.tolerance == 1e-3 and ring4.success.window == 2.0
    assert "success" not in ring4.to_dict()  # the default leaves every digest as it was
    tight = ring4.with_overrides(success={"tolerance": 1e-5, "window": 1.0})
    assert tight.digest() != ring4.digest() and tight.to_dict()["success"] == {"tolerance": 1e-5, "window": 1.0}
    with pytest.raises(ScenarioError, match=r"unknown key 'tolerence'.*'tolerance'"):
        ring4.with_overrides(success={"tolerence": 1e-3})
    with pytest.raises(ScenarioError, match=r"success.tolerance = -0.001 must be > 0 \[m\]"):
        ring4.with_overrides(success={"tolerance": -1e-3})
    with pytest.raises(ScenarioError, match=r"success.window = 0.0 must be > 0 \[s\]"):
        ring4.with_overrides(success={"window": 0.0})
    path = tmp_path / "tight.toml"
    path.write_text((ring4.source and open(ring4.source).read()) + "\n[success]\ntolerance = 1e-9\nwindow = 0.5\n")
    result = run_episode(Job("qp_observer", str(path), 0, max_cycles=120))
    assert result.metrics["success"] == 0.0 and result.metrics["time_to_formation"] == math.inf  # 1 nm: never


def test_wilson_stays_within_the_unit_interval():
    assert aggregate.wilson(0, 10)[1] == 0.0 and 0 < aggregate.wilson(0, 10)[2] < 0.35
    assert aggregate.wilson(10, 10)[2] <= 1.0 and 0.65 < aggregate.wilson(10, 10)[1] < 1.0
    p, lo, hi = aggregate.wilson(19, 20)
    assert p == 0.95 and lo < p < hi


def test_the_privileged_view_holds_the_truth_on_a_lossy_channel():
    env = coop_marl.parallel_env("lossy6", max_cycles=40)
    policy = policies.make("qp_privileged", env)
    obs, _ = env.reset(seed=1)
    base = env.unwrapped
    system = base.system
    stale = 0
    for _ in range(30):
        obs, *_ = env.step(policy(obs))
        snap = system.snapshot
        r_d, v_d = system.reference(snap.t)
        for a in env.agents:
            i = base.agent_index[a]
            view = system.privileged_view(i, base.possible_agents)
            assert view.rho == 1 and np.array_equal(view.reference, r_d) and np.array_equal(view.reference_velocity, v_d)
            assert np.array_equal(view.reference_estimate[0], r_d) and np.array_equal(view.reference_estimate[1], v_d)
            assert np.allclose(view.reference_estimate[2], system.reference.acceleration(snap.t))
            assert view.neighbor_deltas.keys() == {base.possible_agents[j] for j in system.comm.neighbors[i]}
            for name, d in view.neighbor_deltas.items():
                assert np.array_equal(d, snap.delta[base.agent_index[name]]) and view.neighbor_ages[name] == 0
            heard = env.local_view(a)  # what the arm itself holds: 80% of the messages lost
            stale += sum(not np.array_equal(heard.neighbor_deltas[n], snap.delta[base.agent_index[n]]) for n in heard.neighbor_deltas)
    env.close()
    assert stale > 0  # the scenario's channel does hide the truth


def test_the_privileged_row_beats_the_reference_where_the_channel_is_lossy():
    short = {"max_cycles": 300}
    errors = {}
    for name in ("qp_observer", "qp_privileged"):
        errors[name] = run_episode(Job(name, "lossy6", 0, **short)).metrics
    assert errors["qp_privileged"]["final_error_mm"] < 0.1 * errors["qp_observer"]["final_error_mm"]
    assert errors["qp_privileged"]["mean_error_mm"] < 0.5 * errors["qp_observer"]["mean_error_mm"]
    assert errors["qp_privileged"]["violations"] == 0


def test_the_privileged_row_runs_through_events_and_dynamic_physics():
    for sc, cap in (("faults8", 1200), ("mismatch4", 60)):
        result = run_episode(Job("qp_privileged", sc, 0, max_cycles=cap))
        assert result.failed is None, result.failed
        assert result.metrics["violations"] == 0
    assert policies.is_privileged("qp_privileged") and not policies.is_privileged("qp_observer")
    with pytest.raises(coop_marl.errors.PolicyError, match="takes no 'predict'"):
        policies.make("qp_privileged", coop_marl.parallel_env("ring4"), predict=True)


def test_the_board_leaves_the_privileged_row_out_of_its_ranks_and_reports_headroom(tmp_path):
    from coop_marl.benchmark.leaderboard import run_leaderboard, summary

    out = tmp_path / "b"
    rows = ["qp_observer", "zero", "qp", "qp_privileged"]
    run_leaderboard(["lossy6"], rows, [0, 1], out, max_cycles=40, progress=False)
    meta = json.loads((out / "results.json").read_text())["meta"]
    group = meta["aggregates"]["iiwa: challenge"]
    ceiling = next(a for a in group if a["policy"] == "qp_privileged")
    assert ceiling["privileged"] and ceiling["probability_of_improvement"] is None
    assert all(not a["privileged"] for a in group if a["policy"] != "qp_privileged")
    best = max((a for a in group if not a["privileged"]), key=lambda a: a["iqm"][0])
    room = meta["headroom"]["iiwa: challenge"]
    assert room["ceiling"] == "qp_privileged" and room["best"] == best["policy"] == "qp_observer"
    assert room["headroom"][0] == pytest.approx(ceiling["iqm"][0] - best["iqm"][0])
    assert room["headroom"][1] < room["headroom"][0] < room["headroom"][2]
    assert {r["row"] for r in meta["success"]["iiwa: challenge"]} == set(rows)
    text = (out / "leaderboard.md").read_text()
    assert "| – | qp_privileged (privileged) |" in text and "| 1 | qp_observer |" in text
    assert "## Headroom" in text and "| iiwa: challenge | qp_privileged |" in text
    assert "iiwa: challenge: solved by no row." in text  # 40 steps: nobody in formation for 2 s
    said = summary(out)
    assert "– qp_privileged (privileged)" in said and "headroom: qp_privileged − qp_observer" in said
    page = (out / "index.html").read_text()
    assert 'id="headroom"' in page and 'id="success"' in page
    csv = (out / "results.csv").read_text()
    assert ",success," in csv and ",time_to_formation," in csv and ",time_in_formation," in csv


def test_an_episode_stored_before_the_formation_records_runs_again(tmp_path, capsys):
    from coop_marl.cli import main

    args = ["leaderboard", "--scenarios", "ring4", "--policies", "zero", "--seeds", "0", "--max-cycles", "5", "--no-progress",
            "--out", str(tmp_path)]
    assert main(args) == 0
    stream = tmp_path / "episodes.jsonl"
    lines = stream.read_text().splitlines()
    old = json.loads(lines[1])
    for key in ("success", "time_to_formation", "time_in_formation"):
        del old["metrics"][key]
    stream.write_text("\n".join([lines[0], json.dumps(old)]) + "\n")
    capsys.readouterr()
    assert main(args) == 0
    assert "1 episodes: 1 run (0 failed)" in capsys.readouterr().out
    records = json.loads((tmp_path / "results.json").read_text())["records"]
    assert {"success", "time_to_formation", "time_in_formation"} <= {r["metric"] for r in records}
