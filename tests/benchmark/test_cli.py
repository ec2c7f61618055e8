"""The command line's doors: every bad input is one line on stderr that names the value, exit 2,
nothing written; an interrupted leaderboard resumes to the records an uninterrupted one gives."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coop_marl.cli import main

BAD_TOML = {
    "unknown_key.toml": 'name = "u"\nnum_armz = 4\n',
    "wrong_type.toml": 'name = "w"\nnum_arms = "six"\n',
    "syntax.toml": 'name = "s"\nnum_arms = = 4\n',
}

CASES = [
    (["leaderboard", "--seeds", "-1"], "argument --seeds: '-1' is not a whole number >= 0"),
    (["leaderboard", "--seeds", "one"], "argument --seeds: 'one' is not a whole number >= 0"),
    (["leaderboard", "--seeds", "0", "0"], "repeats a seed"),
    (["leaderboard", "--max-cycles", "0"], "argument --max-cycles: '0' is not a whole number >= 1"),
    (["leaderboard", "--jobs", "0"], "argument --jobs: '0' is not a whole number >= 1"),
    (["leaderboard", "--jobs", "-3"], "argument --jobs: '-3' is not a whole number >= 1"),
    (["leaderboard", "--episodes", "0"], "argument --episodes: '0' is not a whole number >= 1"),
    (["leaderboard", "--scenarios", "missing.toml"], "'missing.toml' is neither a bundled scenario, an existing file nor a tag"),
    (["leaderboard", "--scenarios", "{unknown_key.toml}"], "num_armz"),
    (["leaderboard", "--scenarios", "{wrong_type.toml}"], "num_arms must be an integer; got 'six'"),
    (["leaderboard", "--scenarios", "{syntax.toml}"], "syntax.toml"),
    (["leaderboard", "--policies", "nonsense"], "unknown policy 'nonsense'; registered policies are"),
    (["leaderboard", "--policies", "qp_observr"], "unknown policy 'qp_observr' (did you mean 'qp_observer'?)"),
    (["leaderboard", "--scenarios", "rng4"], "'rng4' (did you mean 'ring4'?) is neither a bundled scenario"),
    (["leaderboard", "--scenarios", "challnge"], "'challnge' (did you mean 'challenge'?) is neither"),
    (["leaderboard", "--policies"], "--policies was given no policy"),
    (["leaderboard", "--rank-by", "links"], "--rank-by 'links': expected a metric with a direction"),
    (["leaderboard", "--address", "auto"], "--address 'auto' is for the Ray backend"),
    (["leaderboard", "--engine", "system", "--backend", "ray"], "--engine system steps a cell's seeds in one process"),
    (["leaderboard", "--out", "{a_file}"], "is a file; give a folder"),
    (["leaderboard", "--bogus"], "coop-marl leaderboard: unrecognized arguments: --bogus (see coop-marl leaderboard --help)"),
    (["demo", "--policy", "qp"], "coop-marl demo: unrecognized arguments: --policy qp (see coop-marl demo --help)"),
    (["train", "--algorithms", "sac"], "--algorithms 'sac': expected some of"),
    (["train", "--algorithms", "residual_pp"], "--algorithms 'residual_pp' (did you mean 'residual_ppo'?): expected"),
    (["train", "--seeds", "-1"], "argument --seeds: '-1' is not a whole number >= 0"),
    (["train", "--steps", "0"], "argument --steps: '0' is not a whole number >= 1"),
    (["train", "--set", "lr=1"], "--set 'lr=1': expected KEY=VALUE"),
    (["train", "--set", "learnig_rate=1"], "--set 'learnig_rate=1' (did you mean 'learning_rate'?): expected KEY=VALUE"),
    (["train", "--set", "n_steps=abc"], "'abc' is not a number"),
    (["train", "--set", "n_steps=0"], "n_steps = 0"),
    (["train", "--hyperparams", "missing.toml"], "missing.toml"),
    (["train", "--scenarios", "{wrong_type.toml}"], "num_arms must be an integer"),
    (["train", "--learn-threads", "0"], "argument --learn-threads: '0' is not a whole number >= 1"),
    (["render", "--out", "x.avi"], "--out 'x.avi': .avi is not a format render writes"),
    (["render", "--out", "noext"], "no extension is not a format render writes"),
    (["render", "--out", "nowhere/x.gif"], "the folder 'nowhere' does not exist"),
    (["render", "--steps", "0"], "argument --steps: '0' is not a whole number >= 1"),
    (["render", "--every", "0"], "argument --every: '0' is not a whole number >= 1"),
    (["render", "--seed", "-1"], "argument --seed: '-1' is not a whole number >= 0"),
    (["render", "--scenario", "{unknown_key.toml}"], "num_armz"),
    (["render", "--policy", "nonsense"], "unknown policy 'nonsense'"),
    (["demo", "--steps", "0"], "argument --steps: '0' is not a whole number >= 1"),
    (["demo", "--seed", "-2"], "argument --seed: '-2' is not a whole number >= 0"),
    (["demo", "--scenario", "missing"], "missing"),
    (["scenario", "show", "{syntax.toml}"], "syntax.toml"),
    (["scenario", "show", "missing.toml"], "missing.toml"),
    (["scenario", "show", "{wrong_type.toml}"], "scenario file 'wrong_type.toml': scenario.num_arms must be an integer"),
    (["scenario", "show", "{unknown_key.toml}"], "scenario file 'unknown_key.toml': unknown key 'num_armz'"),
    (["checkpoint", "convert", "no_such_run"], "'no_such_run' not found"),
    (["checkpoint", "convert", "gone.zip", "--scenario", "ring4", "--mode", "residual"], "checkpoint 'gone.zip' not found"),
    (["checkpoint", "convert", "."], "checkpoint folder '.' has no model.zip; expected a run folder of coop-marl train"),
    (["bench", "--out", "{a_file}"], "is a file"),
    (["bench", "--out", "a_file/below"], "--out 'a_file/below': the folder cannot be made (Not a directory)"),
    (["leaderboard", "--policies", "qp", "--scenarios", "ring4", "--out", "a_file/below"], "the folder cannot be made (Not a directory)"),
    (["train", "--scenarios", "ring4", "--out", "a_file/below"], "--out 'a_file/below': the folder cannot be made"),
    (["nonsense"], "invalid choice: 'nonsense'"),
]


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_a_bad_input_is_one_line_exit_2_and_nothing_written(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for name, text in BAD_TOML.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "a_file").write_text("")
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = [a.strip("{}") for a in argv]  # {name}: a file this test wrote
    if argv[0] in ("leaderboard", "bench", "train") and "--out" not in argv:
        argv += ["--out", "out"]
    with pytest.raises(SystemExit) if _argparse_level(message) else _nothing():
        code = main(argv)
        assert code == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def _argparse_level(message: str) -> bool:
    return message.startswith("argument ") or "unrecognized arguments" in message or "invalid choice" in message


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is SystemExit:
            assert exc[1].code == 2
            return True
        return False


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["leaderboard", "--jobs", "zero"])
    assert e.value.code == 2


def test_debug_shows_the_traceback(tmp_path):
    (tmp_path / "bad.toml").write_text('name = "w"\nnum_arms = "six"\n')
    with pytest.raises(Exception, match="num_arms must be an integer"):
        main(["leaderboard", "--debug", "--scenarios", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o")])


def _records(folder: Path) -> dict:
    recs = json.loads((folder / "results.json").read_text())["records"]
    return {(r["policy"], r["scenario"], r["seed"], r["metric"]): r["value"] for r in recs if r["metric"] != "controller_us"}


@pytest.mark.slow
def test_a_board_killed_mid_run_resumes_to_the_records_of_an_uninterrupted_one(tmp_path):
    args = ["leaderboard", "--scenarios", "ring4", "star6", "--policies", "qp", "zero", "--seeds", "0", "1", "2",
            "--max-cycles", "60", "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "coop_marl.cli", *args, "--out", str(cut)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    stream = cut / "episodes.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (stream.is_file() and len(stream.read_text().splitlines()) >= 4):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    lines = stream.read_text().splitlines()
    assert 4 <= len(lines) < 13, "killed between the third episode and the last"  # header + 12 episodes when whole
    assert not (cut / "results.json").exists()
    assert main(args + ["--out", str(cut)]) == 0
    assert _records(cut) == _records(tmp_path / "whole")
    kept = [json.loads(line) for line in (cut / "episodes.jsonl").read_text().splitlines()[1:]]
    jobs = [(k["job"]["policy"], k["job"]["scenario"], k["job"]["seed"]) for k in kept]
    assert len(jobs) == 12 and len(set(jobs)) == 12  # each episode once: the finished ones were not run again


def test_a_line_cut_short_is_dropped_and_an_episode_under_another_key_runs_again(tmp_path):
    from coop_marl.benchmark.leaderboard import EpisodeStream
    from coop_marl.benchmark.rollout import EpisodeResult, Job

    path = tmp_path / "episodes.jsonl"
    a, b, c = Job("qp", "ring4", 0), Job("qp", "ring4", 1), Job("zero", "ring4", 0)
    s = EpisodeStream(path, {a: "k1", b: "k1", c: "k1"})
    s.add(EpisodeResult(a, {"team_return": 1.5}, [0.1], [0.2]))
    s.add(EpisodeResult(b, {}, [], [], failed="boom"))  # a failure is tried again
    s.add(EpisodeResult(c, {"team_return": 0.5}, [0.1], [0.2]))
    with path.open("a") as f:
        f.write('{"key": "k1", "job": {"policy": "qp", "scen')  # a kill mid-write
    again = EpisodeStream(path, {a: "k1", b: "k1", c: "k1"})
    assert sorted(again.done, key=str) == sorted([a, c], key=str) and again.done[a].metrics == {"team_return": 1.5}
    assert len(path.read_text().splitlines()) == 3  # the cut line is gone: the next append starts a line of its own
    other = EpisodeStream(path, {a: "k2", c: "k1"})  # a's scenario or checkpoint changed: a runs again, c does not
    assert list(other.done) == [c]
    assert list(EpisodeStream(path, {c: "k1"}).done) == [c]  # a board without a: a's stale line is gone, c's kept
    assert list(EpisodeStream(path, {a: "k1", c: "k1"}).done) == [c]
    assert EpisodeStream(path, {c: "k1"}, resume=False).done == {}
    assert EpisodeStream(path, {c: "k1"}).done == {}  # resume=False rewrote the file


def test_a_board_grown_by_a_row_resumes_the_rows_it_had_and_says_what_ran(tmp_path, capsys):
    args = ["leaderboard", "--scenarios", "ring4", "--seeds", "0", "1", "--max-cycles", "5", "--no-progress", "--out", str(tmp_path)]
    assert main(args + ["--policies", "zero"]) == 0
    assert "2 episodes: 2 run (0 failed)" in capsys.readouterr().out
    assert main(args + ["--policies", "zero", "qp"]) == 0
    assert "4 episodes: 2 resumed from episodes.jsonl, 2 run (0 failed)" in capsys.readouterr().out
    assert main(args + ["--policies", "zero", "qp"]) == 0
    assert "4 episodes: 4 resumed from episodes.jsonl, 0 run (0 failed)" in capsys.readouterr().out
    meta = json.loads((tmp_path / "results.json").read_text())["meta"]
    assert meta["episodes"] == {"total": 4, "run": 0, "resumed": 4, "failed": 0}
    assert main(args + ["--policies", "zero", "qp", "--restart"]) == 0
    assert "4 episodes: 4 run (0 failed)" in capsys.readouterr().out


def test_an_output_folder_is_made_or_refused_by_name(tmp_path, monkeypatch):
    from coop_marl.argtypes import output_folder
    from coop_marl.errors import CoopMarlError

    made = output_folder(tmp_path / "a" / "b", "--out")
    assert made.is_dir() and made == tmp_path / "a" / "b"
    assert output_folder(made) == made  # an existing folder is taken as it is
    (tmp_path / "f").write_text("x")
    with pytest.raises(CoopMarlError, match=r"^--runs '.*f' is a file; expected a folder"):
        output_folder(tmp_path / "f", "--runs")
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(CoopMarlError, match=r"^--out '.*b': the folder is not writable"):
        output_folder(made)


@pytest.mark.parametrize("argv", [["scenario", "schema"], ["scenario", "show", "ring4"]])
def test_a_reader_that_goes_away_stops_the_command_quietly(argv):
    """``coop-marl scenario schema | head`` printed a BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "coop_marl.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # no reader left: the command's first write finds the pipe broken
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == "", err


def test_an_episode_key_follows_its_scenario_content_and_checkpoint_files(tmp_path):
    from coop_marl.benchmark.leaderboard import episode_keys
    from coop_marl.benchmark.rollout import Job

    toml = tmp_path / "mine.toml"
    toml.write_text('name = "mine"\nmax_cycles = 50\n')
    ckpt = tmp_path / "run"
    ckpt.mkdir()
    (ckpt / "policy.json").write_text("{}")
    mine, ring, learned = Job("qp", str(toml), 0), Job("qp", "ring4", 0), Job("residual_ppo", "ring4", 0, str(ckpt))
    before = episode_keys([mine, ring, learned])
    assert len(set(before.values())) == 3
    toml.write_text('name = "mine"\nmax_cycles = 60\n')
    (ckpt / "policy.json").write_text('{"retrained": true}')
    after = episode_keys([mine, ring, learned])
    assert after[ring] == before[ring] and after[mine] != before[mine] and after[learned] != before[learned]


def test_results_csv_names_a_scenario_file_as_the_tables_do_and_keeps_its_path(tmp_path):
    import csv

    toml = tmp_path / "mine.toml"
    toml.write_text('name = "mine"\nmax_cycles = 4\n')
    out = tmp_path / "o"
    assert main(["leaderboard", "--scenarios", str(toml), "ring4", "--policies", "zero", "--seeds", "0", "--max-cycles", "3",
                 "--no-progress", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {(r["scenario"], r["source"]) for r in rows} == {("mine", str(toml)), ("ring4", "")}
    assert "\n## mine\n" in (out / "leaderboard.md").read_text()  # the name the tables give it


def test_a_second_board_in_the_same_out_is_refused_unless_it_grows_the_first_or_replaces_it(tmp_path, capsys):
    out = tmp_path / "results"
    first = ["leaderboard", "--scenarios", "ring4", "--policies", "zero", "--seeds", "0", "--max-cycles", "3", "--no-progress",
             "--out", str(out)]
    assert main(first) == 0
    report = (out / "results.json").read_text()
    capsys.readouterr()
    other = ["leaderboard", "--scenarios", "star6", "--policies", "qp", "--seeds", "0", "--max-cycles", "3", "--no-progress",
             "--out", str(out)]
    assert main(other) == 2
    said = capsys.readouterr()
    assert said.out == "" and len(said.err.strip().splitlines()) == 1
    assert f"--out '{out}' holds the report of another board (zero on ring4, seeds 0)" in said.err
    assert "this one (qp on star6, seeds 0) would replace it" in said.err and "add --replace" in said.err
    assert (out / "results.json").read_text() == report  # nothing replaced
    assert main(first[:5] + ["qp"] + first[5:]) == 0  # grown by a row: goes on, resuming zero's episode
    assert "2 episodes: 1 resumed from episodes.jsonl" in capsys.readouterr().out
    assert main(other + ["--replace"]) == 0
    assert json.loads((out / "results.json").read_text())["meta"]["command"]["scenarios"] == ["star6"]


def test_what_a_board_and_a_training_write_by_default_is_not_for_git():
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        pytest.skip("not a git work tree")
    paths = ["results/episodes.jsonl", "results/index.html", "results/results.json", "results/leaderboard.md",
             "results/plots/summary.png", "runs/residual_ppo_ring4_s0/config.json"]
    found = subprocess.run(["git", "check-ignore", *paths], cwd=root, capture_output=True, text=True).stdout.split()
    assert found == paths


def test_the_rows_are_warmed_up_before_the_bar_and_the_timed_episodes(tmp_path, capsys):
    """The first call of a compiled pass in a process compiles or loads it: a short unmeasured episode
    of each row runs first, and the board says so before its progress bar."""
    from coop_marl.benchmark import leaderboard

    jobs = [leaderboard.Job("qp", "ring4", s, max_cycles=5) for s in (0, 1)] + [leaderboard.Job("zero", "ring4", 0, max_cycles=5)]
    assert [(j.policy, j.max_cycles) for j in leaderboard.warm_up_jobs(jobs)] == [("qp", 2), ("zero", 2)]
    assert main(["leaderboard", "--scenarios", "ring4", "--policies", "zero", "--seeds", "0", "--max-cycles", "3",
                 "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    order = [err.index(s) for s in ("warming up: a 2-step episode of each of the 1 rows", "episodes:", "writing the reports")]
    assert order == sorted(order), err
    assert err.index("warming up") == 0 or not err[: err.index("warming up")].strip()  # a bad input's error is the one line before it


@pytest.mark.parametrize("engine", ["system", "episodes"])
def test_first_use_compilation_is_charged_to_no_row(tmp_path, engine):
    """In a fresh process, qp's controller time on the first board is the second board's, not the
    compiled pass's loading (686 µs per agent-step against 13 µs)."""
    code = f"""
import json, sys
from coop_marl.cli import main
for out in ("a", "b"):
    assert main(["leaderboard", "--scenarios", "ring4", "--policies", "qp", "--seeds", "0", "1", "--max-cycles", "40",
                 "--engine", "{engine}", "--no-progress", "--out", sys.argv[1] + "/" + out]) == 0
"""
    subprocess.run([sys.executable, "-c", code, str(tmp_path)], check=True, capture_output=True, timeout=300)
    us = [[r["value"] for r in json.loads((tmp_path / x / "results.json").read_text())["records"] if r["metric"] == "controller_us"]
          for x in "ab"]
    assert max(us[0]) < 5 * max(us[1]) + 20, us
