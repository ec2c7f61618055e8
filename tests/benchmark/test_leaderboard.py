"""The leaderboard (the package's main job) and the episode renderer."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import coop_marl
from coop_marl import policies
from coop_marl.benchmark import report
from coop_marl.benchmark.leaderboard import DEFAULT_POLICIES
from coop_marl.cli import main as cli
from coop_marl.learning import zoo


def _values(records, scenario=None):
    return {
        (r["policy"], r["scenario"], r["seed"], r["metric"]): r["value"]
        for r in records
        if r["metric"] != "controller_us" and (scenario is None or r["scenario"] == scenario)
    }


@pytest.mark.slow
def test_quick_holds_every_default_policy_for_every_quick_scenario(quick):
    data = json.loads((quick / "results.json").read_text())
    records = data["records"]
    quick_scenarios = coop_marl.list_scenarios("quick")
    seen = {(r["policy"], r["scenario"]) for r in records}
    bundled = zoo.available()
    robot = {s: coop_marl.parallel_env(s).robot.name for s in quick_scenarios}
    # a learned row runs where the zoo has its robot's checkpoint, and the board says where it does not
    runs = {(p, s) for p in DEFAULT_POLICIES for s in quick_scenarios if not policies.is_learned(p) or (p, robot[s]) in bundled}
    assert seen == runs
    skipped = {(k["policy"], k["scenario"]) for k in json.loads((quick / "results.json").read_text())["meta"]["skipped"]}
    assert skipped == {(p, s) for p in DEFAULT_POLICIES for s in quick_scenarios} - runs
    for r in records:
        assert r["metric"] != "failed"
        if r["metric"] in ("team_return", "final_error_mm", "mean_error_mm", "mean_mu", "violations", "links", "controller_us"):
            assert r["value"] is not None and math.isfinite(r["value"]), r
    meta = data["meta"]
    assert meta["package_version"] == coop_marl.__version__ and set(meta["scenario_hashes"]) == set(quick_scenarios)
    table = (quick / "leaderboard.md").read_text()
    for s in quick_scenarios:
        assert f"## {s}" in table
    assert (quick / "results.csv").read_text().startswith("policy,scenario,source,seed,metric,value")
    for s in quick_scenarios + ["summary"] + [f"{s}_pareto" for s in quick_scenarios]:
        assert (quick / "plots" / f"{s}.png").stat().st_size > 1000
    for s in quick_scenarios:  # every scenario's header states its network
        assert report.network_conditions(s) in table and "channel: ideal" in report.network_conditions(s)
    # the QP leads the trivial policies on every quick scenario
    v = _values(records)
    for s in quick_scenarios:
        for seed in (0, 1):
            assert v[("qp", s, seed, "final_error_mm")] < v[("zero", s, seed, "final_error_mm")]
            assert v[("qp", s, seed, "violations")] == 0


@pytest.mark.slow
def test_same_command_same_numbers(quick, tmp_path):
    assert cli(["leaderboard", "--quick", "--scenarios", "ring4", "--out", str(tmp_path), "--no-progress"]) == 0
    again = _values(json.loads((tmp_path / "results.json").read_text())["records"])
    first = _values(json.loads((quick / "results.json").read_text())["records"], "ring4")
    assert again == first


def test_a_broken_policy_is_a_failed_row(tmp_path):
    class Broken(policies.Policy):
        def __call__(self, observations):
            raise RuntimeError("boom")

    policies.register("broken", Broken)
    try:
        assert cli(["leaderboard", "--scenarios", "ring4", "--policies", "zero", "broken", "--seeds", "0",
                    "--max-cycles", "20", "--out", str(tmp_path), "--no-progress"]) == 1  # a failed episode: non-zero
    finally:
        policies.POLICIES.pop("broken")
    table = (tmp_path / "leaderboard.md").read_text()
    assert "| – | broken | – | failed: RuntimeError: boom" in table and "| 1 | zero | – |" in table
    recs = json.loads((tmp_path / "results.json").read_text())["records"]
    assert any(r["policy"] == "broken" and r["metric"] == "failed" for r in recs)


def test_parallel_jobs_give_the_same_numbers(tmp_path):
    args = ["leaderboard", "--scenarios", "ring4", "--policies", "qp", "random", "--seeds", "0", "1", "--max-cycles", "40", "--no-progress"]
    assert cli(args + ["--out", str(tmp_path / "a")]) == 0
    assert cli(args + ["--out", str(tmp_path / "b"), "--jobs", "2"]) == 0
    a = _values(json.loads((tmp_path / "a" / "results.json").read_text())["records"])
    b = _values(json.loads((tmp_path / "b" / "results.json").read_text())["records"])
    assert a == b


def test_the_system_engine_gives_the_board_s_numbers(tmp_path):
    """--engine system: qp_observer's seeds stepped as copies of one system (zero's one at a
    time, which the system cannot step), a cell to each of two workers; the records of the
    default (the serial path: tests/benchmark/test_copies.py)."""
    args = ["leaderboard", "--scenarios", "ring4", "lossy6", "--policies", "qp_observer", "zero", "--seeds", "0", "1",
            "--max-cycles", "20", "--no-progress"]
    assert cli(args + ["--out", str(tmp_path / "a")]) == 0
    assert cli(args + ["--out", str(tmp_path / "c"), "--engine", "system", "--jobs", "2"]) == 0
    a, c = (json.loads((tmp_path / x / "results.json").read_text()) for x in "ac")
    assert _values(a["records"]) == _values(c["records"])
    assert c["meta"]["command"]["engine"] == "system" and a["meta"]["command"]["engine"] == "episodes"


def test_render_writes_a_gif(tmp_path):
    out = tmp_path / "ep.gif"
    assert cli(["render", "--scenario", "ring4", "--steps", "12", "--every", "4", "--out", str(out)]) == 0
    import imageio.v2 as imageio

    frames = imageio.mimread(out)
    assert len(frames) == 3 and frames[0].shape[1] == 2 * coop_marl.load_scenario("ring4").camera.width
    assert np.asarray(frames[0]).std() > 5


@pytest.mark.slow
def test_bench_quick_writes_a_finite_report(tmp_path):
    assert cli(["bench", "--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "bench.json").read_text())

    def numbers(x):
        if isinstance(x, dict):
            for v in x.values():
                yield from numbers(v)
        elif isinstance(x, list):
            for v in x:
                yield from numbers(v)
        elif isinstance(x, (int, float)) and not isinstance(x, bool):
            yield x

    values = list(numbers(report))
    assert len(values) > 30 and all(math.isfinite(v) for v in values)
    assert report["ring4_kinematic"]["steps_per_s"] > 0 and report["qp_split"]["bare_solve"] > 0
    assert "## Scaling" in (tmp_path / "bench.md").read_text() and (tmp_path / "scaling.png").stat().st_size > 1000
    goals = {g["goal"]: g for g in report["goals"]}  # the quick run stops at N = 16: no per-arm goals
    qp = goals["QP command per agent-step (compiled pass) / bare native daqp call"]
    assert qp["measured"] == report["qp_split"]["compiled_command"] / report["qp_split"]["bare_solve"]
    assert qp["met"] == (qp["measured"] <= 1.5) and "## Goals" in (tmp_path / "bench.md").read_text()
    assert report["qp_split"]["batched"] and "daqp (C, from compiled code)" in report["qp_split"]["backends"]
    assert not any(name.startswith("per-arm") for name in goals)


def test_the_time_inside_pybullet_is_part_of_the_step_and_leaves_the_world_as_it_was():
    from coop_marl.benchmark import bench

    kinematic = coop_marl.parallel_env("line8", max_cycles=10**6)  # arms far apart, no obstacle: PyBullet is never asked
    assert bench.pybullet_time(kinematic, 20)[0] == 0.0
    kinematic.close()
    envs = [coop_marl.parallel_env("ring4", physics="dynamic", max_cycles=10**6)]
    # line8's arms 3 m apart cannot touch: three PyBullet clients step them
    envs.append(coop_marl.parallel_env("line8", physics="dynamic", max_cycles=10**6, layout={"kind": "line", "spacing": 3.0},
                                       arms_per_world=3))
    assert [len(e.world.clients.worlds) for e in envs] == [1, 3]
    for env in envs:
        w = env.world
        before = [(p, name, getattr(p, name)) for p in w.clients.worlds for name in ("step", "motors", "get_joints")]
        inside, step = bench.pybullet_time(env, 20)
        assert 0.0 < inside < step  # stepping the physics is part, never all, of a dynamic step
        assert all(getattr(obj, name) == f for obj, name, f in before)
        env.close()


def test_stdout_carries_only_what_the_command_prints():
    """PyBullet's banner and its argv[0]= line per connection stay off stdout."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "coop_marl.cli", "demo", "--steps", "3"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    assert "argv[0]" not in proc.stdout and "pybullet build time" not in proc.stdout
    assert proc.stdout.splitlines()[0].startswith("ring4-v0: 4 iiwa arms")


def test_a_scenario_given_as_a_path_is_named_by_its_name_inside_out(tmp_path, monkeypatch):
    scenario_file = tmp_path / "elsewhere" / "my5.toml"
    scenario_file.parent.mkdir()
    scenario_file.write_text('name = "mine"\nnum_arms = 3\nmax_cycles = 5\n[layout]\nkind = "circle"\nradius = 1.0\n')
    monkeypatch.chdir(tmp_path)
    for given in (str(scenario_file), "elsewhere/my5.toml"):
        out = tmp_path / f"out_{len(given)}"
        assert cli(["leaderboard", "--scenarios", given, "--policies", "zero", "--seeds", "0", "--out", str(out), "--no-progress"]) == 0
        assert "## mine" in (out / "leaderboard.md").read_text()
        assert (out / "plots" / "mine.png").is_file()
    assert sorted(p.name for p in scenario_file.parent.iterdir()) == ["my5.toml"]  # nothing written beside it


@pytest.mark.parametrize("policy, message", [
    ("nosuch", r"unknown policy 'nosuch'; registered policies are"),
    ("rllib", r"'rllib' is a learned policy and needs its checkpoint; pass rllib=PATH"),
    ("qp=nosuchdir", r"qp=nosuchdir: 'qp' takes no checkpoint; pass it as qp"),
    ("residual_ppo=/nonexistent/run", r"residual_ppo=/nonexistent/run on ring4: checkpoint '/nonexistent/run' does not exist"),
    ("residual_ppo:mine", r"'residual_ppo:mine': a row's own name comes with its checkpoints, as NAME:LABEL=RUN\[,RUN...\].*got no checkpoint"),
    ("qp", r"rows \['qp'\] are named twice; give a row its own name with NAME:LABEL=RUN"),
])
def test_policies_are_checked_before_the_first_episode(tmp_path, capsys, policy, message):
    import re

    assert cli(["leaderboard", "--scenarios", "ring4", "--policies", "qp", policy, "--seeds", "0", "--out", str(tmp_path / "o"),
                "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


def test_the_render_error_axis_is_logarithmic_only_across_decades_and_labels_no_minor_ticks():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    from coop_marl.benchmark.render import error_axis

    t = np.arange(100) * 0.02
    fig, (wide, narrow) = plt.subplots(2)
    error_axis(wide, t, np.geomspace(0.2, 1e-6, 100))
    error_axis(narrow, t, np.linspace(0.03, 0.02, 100))
    assert wide.get_yscale() == "log" and isinstance(wide.yaxis.get_minor_formatter(), NullFormatter)
    assert narrow.get_yscale() == "linear"
    plt.close(fig)


def test_interleaved_rates_count_agent_steps_over_the_time_each_loop_took():
    from coop_marl.benchmark import bench

    now, order = [0.0], []

    def loop(name, cost):
        def step():
            order.append(name)
            now[0] += cost
        return step

    loops = {"a": (loop("a", 2e-4), 4, 5), "b": (loop("b", 1e-4), 1, 10)}
    rates = bench.interleaved_rates(loops, blocks=3, clock=lambda: now[0])
    assert order == (["a"] * 5 + ["b"] * 10) * 3  # alternating blocks
    assert rates["a"] == pytest.approx(4 / 2e-4) and rates["b"] == pytest.approx(1 / 1e-4)


def test_render_runs_the_scenarios_episode_unless_told_otherwise(tmp_path):
    import imageio.v3 as iio

    from coop_marl.cli import main

    path = tmp_path / "short.toml"
    path.write_text('name = "short"\nnum_arms = 2\ntopology = { kind = "line" }\nmax_cycles = 5\ncamera = { width = 32, height = 24 }\n')
    assert main(["render", "--scenario", str(path), "--every", "1", "--out", str(tmp_path / "e.gif"), "--no-progress"]) == 0
    assert iio.improps(tmp_path / "e.gif").shape[0] == 5  # one frame per step of the 5-step episode


@pytest.mark.parametrize("shape", [(24, 32), (480, 640)])
def test_the_render_panel_fits_its_chart_in_any_frame_without_a_layout_warning(shape):
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from coop_marl.benchmark.render import _compose

    frame = np.zeros((*shape, 3), dtype=np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # tight_layout's "not applied" on a frame too small for the chart
        out = _compose(frame, [1e-2, 1e-4, 1e-6], [0.1, 0.1, 0.1], 0.02, 3, plt)
    assert out.shape == (shape[0], 2 * shape[1], 3) and out[:, shape[1]:].min() < 255  # the chart drawn beside the frame


def test_the_pareto_front_keeps_the_points_no_other_beats_on_both_axes():
    points = [(1.0, 5.0), (0.3, 6.0), (0.5, 4.0), (1.0, 4.0), (0.0, 9.0), (0.5, 4.0), (float("nan"), 1.0)]
    # (1, 5) and (1, 4) are beaten by (0.5, 4); equal points stay (neither beats the other)
    assert report.pareto_front(points) == [4, 1, 2, 5]


def test_the_network_line_names_the_graph_the_channel_and_the_events_that_change_it():
    line = report.network_conditions("late6")
    assert line == "Network: ring graph of 6 arms, 6 links, informed arm_0, arm_3; channel: delay 10 + 0..10 steps."
    assert "; message noise σ = 0.0002 m at 11 s;" in report.network_conditions("faults8")
    assert "link [2, 3] drops at 8 s" in report.network_conditions("faults8")


def _campaign(folder, runs):
    """A campaign folder of runs made of the zoo's checkpoints: (name, zoo checkpoint, algorithm,
    label, seed, finished) each, with the config.json that coop-marl train writes beside them."""
    import shutil

    from coop_marl.learning import zoo

    for name, (algorithm, robot), label, seed, finished in runs:
        run = folder / name
        shutil.copytree(zoo.find(algorithm, robot), run)
        cfg = {"algorithm": algorithm, "robot": robot, "scenario": label, "seed": seed,
               "agent_steps": 100 if finished else 50, "hyperparams": {"total_steps": 100}}
        (run / "config.json").write_text(json.dumps(cfg))
    return folder


def test_a_row_over_several_robots_runs_each_scenario_on_its_robots_checkpoints(tmp_path):
    from coop_marl.benchmark import leaderboard
    from coop_marl.errors import PolicyError
    from coop_marl.learning import zoo

    iiwa, panda = str(zoo.find("residual_ppo", "iiwa")), str(zoo.find("residual_ppo", "panda"))
    ckpt = ",".join([iiwa, panda, iiwa + "/"])  # two iiwa runs, one Panda run
    jobs = leaderboard.episode_jobs([("residual_ppo", ckpt)], ["residual_ppo"], ["ring4", "panda4"], [0, 1, 2], episodes=1)
    by = {sc: [j.checkpoint for j in jobs if j.scenario == sc] for sc in ("ring4", "panda4")}
    assert by["ring4"] == [iiwa, iiwa + "/", iiwa]  # seed k on the k mod 2-th iiwa run
    assert by["panda4"] == [panda, panda, panda]
    assert leaderboard.check_policies([("residual_ppo", ckpt)], ["ring4", "panda4"])  # each scenario takes its robot's
    with pytest.raises(PolicyError, match=r"on panda4: none of the row's checkpoints is of the panda \(they are of the iiwa\)"):
        leaderboard.check_policies([("residual_ppo", iiwa)], ["ring4", "panda4"])
    skipped = {}  # on a board with a scenario of its robot, such a row skips the others and says why
    leaderboard.check_policies([("residual_ppo", iiwa)], ["ring4", "panda4"], skipped=skipped, skip_missing_zoo=False)
    assert skipped == {(("residual_ppo", iiwa), "panda4"): "the row has no panda checkpoint (its runs are of the iiwa)"}
    with pytest.raises(PolicyError, match="none of the row's checkpoints is of the panda"):  # and a board it fits nowhere is an error
        leaderboard.check_policies([("residual_ppo", iiwa)], ["panda4"], skipped={}, skip_missing_zoo=False)


def test_a_zoo_name_in_policies_skips_a_robot_the_zoo_lacks_with_the_default_board_s_reason(tmp_path, capsys):
    from coop_marl.benchmark import leaderboard
    from coop_marl.cli import main
    from coop_marl.errors import PolicyError

    why = "the model zoo has no gate_mappo checkpoint for the panda"  # the zoo's gate is the iiwa's only
    skipped = {}  # --policies names the row (skip_missing_zoo off): it still skips the Panda, as the default board does
    leaderboard.check_policies([("gate_mappo", None), ("zero", None)], ["ring4", "panda4"], skipped=skipped, skip_missing_zoo=False)
    assert skipped == {(("gate_mappo", None), "panda4"): why}
    with pytest.raises(PolicyError, match="gate_mappo"):  # a board it fits nowhere is an error
        leaderboard.check_policies([("gate_mappo", None)], ["panda4"], skipped={}, skip_missing_zoo=False)
    out = tmp_path / "board"
    assert main(["leaderboard", "--policies", "gate_mappo", "zero", "--scenarios", "ring4", "panda4", "--seeds", "0",
                 "--max-cycles", "3", "--out", str(out), "--no-progress"]) == 0
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["skipped"] == [{"policy": "gate_mappo", "scenario": "panda4", "why": why}]


def test_the_policy_checks_build_one_world_per_scenario_for_every_row_and_checkpoint(monkeypatch):
    from coop_marl.benchmark import leaderboard
    from coop_marl.learning import zoo

    built = []
    real = leaderboard.parallel_env
    monkeypatch.setattr(leaderboard, "parallel_env", lambda sc, **kw: built.append(sc) or real(sc, **kw))
    iiwa = str(zoo.find("residual_ppo", "iiwa"))
    specs = [("residual_ppo", f"{iiwa},{iiwa}/"), ("ppo", None), ("qp", None)]
    trained = leaderboard.check_policies(specs, ["ring4", "star6"])
    assert sorted(built) == ["ring4", "star6"]  # not once per row and checkpoint
    assert set(trained[("ppo", None)]) == {"ring4", "star6"} and trained[("qp", None)] == {}
    built.clear()
    leaderboard.check_policies([("qp", None), ("zero", None)], ["ring4"])
    assert built == []  # hand-written rows need no world
    import warnings

    from coop_marl.errors import ScenarioWarning
    from coop_marl.task import scenario

    monkeypatch.setattr(scenario, "_WARNED", set())
    with warnings.catch_warnings():  # a check's world keeps the episode's length: no warning of faults8's late events
        warnings.simplefilter("error", ScenarioWarning)
        leaderboard.check_policies([("ppo", None)], ["faults8"])


def test_a_campaign_folder_gives_one_row_per_algorithm_over_its_finished_runs(tmp_path):
    from coop_marl.benchmark.leaderboard import campaign_rows, campaign_runs
    from coop_marl.errors import CoopMarlError

    folder = _campaign(tmp_path / "c", [
        ("a_s1", ("residual_ppo", "iiwa"), "ring4", 1, True), ("a_s0", ("residual_ppo", "iiwa"), "ring4", 0, True),
        ("a_s2", ("residual_ppo", "iiwa"), "ring4", 2, False), ("p_s0", ("residual_ppo", "panda"), "panda4", 0, True),
        ("z_s0", ("ppo", "iiwa"), "ring4", 0, True)])
    rows, most = campaign_rows(folder)
    assert sorted(rows) == sorted([f"residual_ppo={folder / 'a_s0'},{folder / 'a_s1'},{folder / 'p_s0'}", f"ppo={folder / 'z_s0'}"])
    assert most == 2  # the iiwa's two finished runs; a_s2 is unfinished
    assert campaign_runs(folder)[1] == [folder / "a_s2"]
    _campaign(folder, [("b_s0", ("residual_ppo", "iiwa"), "star6", 0, True)])
    with pytest.raises(CoopMarlError, match=r"residual_ppo has runs of several training sets for the iiwa \(ring4, star6\)"):
        campaign_rows(folder)
    with pytest.raises(CoopMarlError, match="no complete training run in it"):
        campaign_rows(tmp_path)
    with pytest.raises(CoopMarlError, match="no such folder"):
        campaign_rows(tmp_path / "missing")


def test_the_board_of_a_campaign_folder_evaluates_every_run_once(tmp_path, capsys):
    folder = _campaign(tmp_path / "c", [
        ("a_s0", ("residual_ppo", "iiwa"), "ring4", 0, True), ("a_s1", ("residual_ppo", "iiwa"), "ring4", 1, True),
        ("p_s0", ("residual_ppo", "panda"), "panda4", 0, True), ("u_s0", ("ppo", "iiwa"), "ring4", 0, False)])
    for run in ("a_s0", "a_s1", "p_s0"):  # evaluation points for the curves
        (folder / run / "curve.csv").write_text("agent_steps,episodes,return_mean,seconds\n50,1,-3.0,1.0\n100,1,-2.0,2.0\n")
    out = tmp_path / "board"
    assert cli(["leaderboard", "--runs", str(folder), "--policies", "zero", "--scenarios", "ring4", "panda4",
                "--max-cycles", "3", "--out", str(out), "--no-progress"]) == 0
    assert f"{folder / 'u_s0'} is unfinished and left off the board" in capsys.readouterr().err
    records = json.loads((out / "results.json").read_text())
    assert records["meta"]["command"]["seeds"] == [0, 1]  # one per run of the row's largest robot
    assert {r["policy"] for r in records["records"]} == {"zero", "residual_ppo"}
    assert (out / "curves.png").is_file()
    episodes = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()[1:]]
    used = sorted((e["job"]["scenario"], e["job"]["seed"], e["job"]["checkpoint"]) for e in episodes if e["job"]["policy"] == "residual_ppo")
    assert used == [("panda4", 0, str(folder / "p_s0")), ("panda4", 1, str(folder / "p_s0")),
                    ("ring4", 0, str(folder / "a_s0")), ("ring4", 1, str(folder / "a_s1"))]


def test_a_capped_board_warns_once_of_the_events_it_cuts_and_its_headers_say_which_fire(tmp_path):
    import warnings

    from coop_marl.benchmark import leaderboard
    from coop_marl.errors import ScenarioWarning

    scenarios = ["channel:1", "channel:2", "channel:6", "faults8"]  # each with events after step 4
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        leaderboard.run_leaderboard(scenarios, ["zero"], [0], tmp_path / "b", max_cycles=4, progress=False)
    said = [str(w.message) for w in got if issubclass(w.category, ScenarioWarning)]
    assert len(said) == 1, said
    assert said[0].startswith("episodes capped at 4 steps: in 4 of 4 scenarios some events come after the cap and never fire: "
                              "channel:1 (1 of 1), channel:2 (1 of 1), channel:6 (1 of 1), faults8 (")
    header = report.network_conditions("faults8", 1200)  # faults8: events from step 400 (8 s) to 1700 (34 s)
    assert "then link [2, 3] drops at 8 s" in header and "never within the 1200-step cap: link [2, 3] returns at 34 s." in header
    page = (tmp_path / "b" / "leaderboard.md").read_text()
    assert "never within the 4-step cap: link [2, 3] drops at 8 s" in page and "then link" not in page.split("## faults8")[1]


def test_a_scenario_s_plot_files_have_names_every_system_holds():
    from coop_marl.argtypes import is_portable
    from coop_marl.benchmark.report import plot_stem

    assert plot_stem("ring4") == "ring4"  # a bundled name as it is: the boards' plots keep their names
    for name in ("channel:1000", "nominal:1000[held]", "+".join(f"faults:{k}" for k in range(40))):
        for file in (f"{plot_stem(name)}.png", f"{plot_stem(name)}_pareto.png"):
            assert is_portable(file) and ":" not in file, file
    assert len({plot_stem("channel:1000"), plot_stem("channel-1000"), plot_stem("channel:1001")}) == 3


def test_a_board_without_the_anchors_says_so_on_stdout_in_the_tables_and_on_the_page(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli(["leaderboard", "--scenarios", "ring4", "--policies", "qp", "random", "--seeds", "0", "--max-cycles", "3",
                "--no-progress", "--out", str(out)]) == 0
    said = capsys.readouterr().out.splitlines()
    assert "need the anchor rows zero (score 0) and qp_observer (score 100)" in said[0]
    assert "add zero and qp_observer to --policies" in said[0] and said[1].startswith("ring4: 1")
    table = (out / "leaderboard.md").read_text()
    assert "ranked by the normalised score" not in table and "ranked by the mean tracking error on a log scale" in table
    section = table.split("## Aggregates over scenarios and seeds")[1].split("\n## ")[0]
    assert "None. No normalised score" in section
    assert "score: – here, the normalised score and its aggregates need the anchor rows" in table
    assert "need the anchor rows zero (score 0)" in (out / "index.html").read_text()
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["aggregates"] == {"nominal": []} or not any(meta["aggregates"].values())
    assert meta["anchors_missing"] == ["ring4"]


def test_one_scenario_one_run_and_a_scenario_file_read_in_the_singular_and_by_name(tmp_path, capsys):
    toml = tmp_path / "mine.toml"
    toml.write_text('name = "mine"\nmax_cycles = 4\n')
    out = tmp_path / "o"
    assert cli(["leaderboard", "--scenarios", str(toml), "--policies", "qp_observer", "zero", "--seeds", "0",
                "--max-cycles", "3", "--no-progress", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "(1 scenario × 1 run)" in said and "scenarios ×" not in said and "1 runs" not in said
    table = (out / "leaderboard.md").read_text()
    assert "Mean over n = 1 episode per cell" in table
    heads = [line for line in table.splitlines() if line.startswith("### ")]
    assert heads and all(str(tmp_path) not in h for h in heads) and any("(mine; 1 run)" in h for h in heads), heads


def test_a_learned_row_s_training_scenarios_are_named_not_counted():
    assert report._trained_cell(("ring4",), "ring4") == "this scenario"
    assert report._trained_cell(("star6", "grid9", "lossy6"), "ring4") == "star6, grid9 and lossy6"
    assert report._trained_cell(("ring4", "star6"), "ring4") == "this + star6"
    assert report._trained_cell(tuple(f"channel_{k}" for k in range(6)), "ring4") == "channel_0, channel_1 and 4 more"


def test_rows_that_read_the_same_share_a_rank_in_the_board_s_order():
    from coop_marl.benchmark import aggregate
    from coop_marl.benchmark.rollout import EpisodeResult, Job

    assert report.tied_ranks(["100.0 [99.0, 101.0]"] * 3 + ["50.0", "40.0", "40.0"]) == ["1=", "1=", "1=", "4", "5=", "5="]
    assert report.tied_ranks(["3", "2", "1"]) == ["1", "2", "3"]

    def ep(row, seed, e):
        return EpisodeResult(Job(row, "s", seed, label=row), {"mean_error_mm": e})

    # the learned residual a hair better than its base: both read 100.0, tied, the base first as on the board
    results = [ep("zero", k, 100.0) for k in range(3)] + [ep("qp_observer", k, 0.004 + 1e-5 * k) for k in range(3)]
    results += [ep("residual_ppo_observer", k, 0.004 + 1e-5 * k - 1e-9) for k in range(3)] + [ep("qp", k, 0.004 + 1e-5 * k) for k in range(3)]
    rows = ["qp", "qp_observer", "residual_ppo_observer", "zero"]
    found = aggregate.aggregate(aggregate.episode_scores(results), rows, ["s"])
    lines = [line for line in report.aggregate_section({"g": found}) if line.startswith("| ") and "IQM" not in line]
    assert [line.split(" | ")[:2] for line in lines] == [["| 1=", "qp"], ["| 1=", "qp_observer"], ["| 1=", "residual_ppo_observer"],
                                                          ["| 4", "zero"]]


def test_every_row_has_its_own_colour_and_marker_in_every_plot_of_the_board(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from coop_marl.benchmark import aggregate
    from coop_marl.benchmark.rollout import EpisodeResult, Job

    rows = [f"p{k}" for k in range(20)]
    styles = report.policy_styles(rows)
    assert len({s["color"] for s in styles.values()}) == 20  # 20 rows, 20 colours (tab20's), not matplotlib's 10
    assert report.policy_styles(rows) == styles and report.policy_styles(["a", "b"])["a"] == styles["p0"]
    assert len({(s["color"], s["marker"]) for s in report.policy_styles([f"p{k}" for k in range(40)]).values()}) == 40

    board = ["qp", "qp_observer", "gate_mappo", "zero", "random"]
    metrics = {"mean_error_mm": 1.0, "final_error_mm": 1.0, "messages": 1.0}
    results = [EpisodeResult(Job(row, "ring4", s, label=row), {**metrics, "mean_error_mm": 1.0 + k + s / 10, "final_error_mm": 1.0 + k},
                             [0.1, 0.05], [0.2, 0.2], dt=0.01) for k, row in enumerate(board) for s in range(3)]
    figures = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figures.append(fig))
    report.write_plots(results, ["ring4"], board, tmp_path)
    found = aggregate.aggregate(aggregate.episode_scores(results), board, ["ring4"])
    report.write_aggregate_plots({"nominal": found}, tmp_path, report.policy_styles(board))
    want = {row: matplotlib.colors.to_hex(report.policy_styles(board)[row]["color"]) for row in board}
    seen = 0
    for fig in figures:
        for ax in fig.axes:
            handles, labels = ax.get_legend_handles_labels()
            for h, label in zip(handles, labels):
                row = label.split(" ")[-1]
                if row in want:
                    colour = (h.patches[0].get_facecolor() if hasattr(h, "patches") else h.get_color() if hasattr(h, "get_color")
                              else h[0].get_color())
                    assert matplotlib.colors.to_hex(colour) == want[row], (fig, label)
                    seen += 1
            legend = ax.get_legend()
            if legend is not None:  # outside the axes: it covers no curve
                fig.canvas.draw()
                assert legend.get_window_extent().x0 >= ax.get_window_extent().x1 - 1, labels
    assert len(figures) == 5 and seen >= 4 * len(board)  # curves ×2, Pareto, summary, profiles (aggregates: no legend)


def test_pareto_labels_of_points_on_one_another_are_one_label():
    assert report.label_groups([(0, 0), (3, 4), (100, 100), (200, 0), (209, 0), (218, 0)], near=10) == [[0, 1], [2], [3, 4, 5]]
