"""Normalised scores, rliable's aggregates, and the report page in a real headless browser."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess

import numpy as np
import pytest
from scipy import stats

from coop_marl.benchmark import aggregate
from coop_marl.benchmark.rollout import EpisodeResult, Job


def _episode(row: str, scenario: str, seed: int, mean_error_mm: float, failed: str | None = None) -> EpisodeResult:
    return EpisodeResult(Job(row, scenario, seed, label=row), {"mean_error_mm": mean_error_mm}, failed=failed)


def test_the_score_puts_the_log_error_between_the_fixed_anchors():
    results = [_episode("zero", "ring4", s, e) for s, e in ((0, 100.0), (1, 400.0))]  # mean ln ē_zero = ln 200
    results += [_episode("qp_observer", "ring4", s, e) for s, e in ((0, 0.01), (1, 0.04))]  # ln 0.02
    results += [_episode("x", "ring4", 0, 2.0), _episode("x", "ring4", 1, 0.002), _episode("x", "star6", 0, 1.0),
                _episode("x", "ring4", 2, 1.0, failed="boom")]
    lo, hi = math.log(200.0), math.log(0.02)
    assert aggregate.anchors(results) == {"ring4": pytest.approx((lo, hi))}
    scores = aggregate.episode_scores(results)
    assert scores[("x", "ring4", 0)] == pytest.approx(100 * (lo - math.log(2.0)) / (lo - hi))  # 50: halfway in log
    assert scores[("x", "ring4", 0)] == pytest.approx(50.0)
    assert scores[("x", "ring4", 1)] == pytest.approx(125.0)  # 10× below the reference: ln 10 of the span ln 1e4 above 100
    assert np.mean([scores[("zero", "ring4", s)] for s in (0, 1)]) == pytest.approx(0.0)
    assert np.mean([scores[("qp_observer", "ring4", s)] for s in (0, 1)]) == pytest.approx(100.0)
    assert ("x", "star6", 0) not in scores and ("x", "ring4", 2) not in scores  # no anchors there; a failed episode
    assert aggregate.mean_score(scores, "x", "ring4") == pytest.approx(87.5)


def test_the_aggregates_are_rliable_s_statistics_of_the_score_matrix():
    rng = np.random.default_rng(0)
    tasks, seeds = ["a", "b", "c", "d"], range(5)
    scores = {("qp_observer", t, s): 100 + rng.normal(0, 5) for t in tasks for s in seeds}
    scores.update({("x", t, s): 90 + 20 * rng.random() + (40 if t == "a" else 0) for t in tasks for s in seeds})
    scores.update({("far", t, s): 300 + rng.random() for t in tasks for s in seeds})
    before = np.random.get_state()[1].copy()
    found = {a.row: a for a in aggregate.aggregate(scores, ["qp_observer", "x", "far"], tasks, seed=3)}
    assert np.array_equal(np.random.get_state()[1], before)  # numpy's global RNG left as it was
    x = np.array([[scores[("x", t, s)] for t in tasks] for s in seeds])
    y = np.array([[scores[("qp_observer", t, s)] for t in tasks] for s in seeds])
    a = found["x"]
    assert a.tasks == tuple(tasks) and a.runs == 5
    assert a.iqm[0] == pytest.approx(stats.trim_mean(x, 0.25, axis=None))
    assert a.optimality_gap[0] == pytest.approx(100.0 - np.mean(np.minimum(x, 100.0)))
    assert a.mean[0] == pytest.approx(x.mean())
    pairs = np.mean([np.mean(x[:, k][:, None] > y[:, k][None, :]) for k in range(len(tasks))])  # P(X > Y) per task, averaged
    assert a.improvement[0] == pytest.approx(pairs)
    for lo_mid_hi in (a.iqm, a.optimality_gap, a.mean, a.improvement):
        assert lo_mid_hi[1] <= lo_mid_hi[0] <= lo_mid_hi[2] and lo_mid_hi[1] < lo_mid_hi[2]
    assert found["far"].improvement == (1.0, 1.0, 1.0) and found["far"].optimality_gap[0] == 0.0
    assert found["qp_observer"].improvement is None
    share, low, high = a.profile
    assert share[0] == 1.0 and share[-1] == 0.0 and np.all(np.diff(share) <= 0) and np.all(low <= share + 1e-12)
    tau = aggregate.TAUS
    k = int(np.argmin(np.abs(tau - 100.0)))
    assert share[k] == pytest.approx(np.mean(x > tau[k]))
    again = {a.row: a for a in aggregate.aggregate(scores, ["x"], tasks, seed=3)}["x"]
    assert again.iqm == a.iqm and again.improvement == a.improvement  # seeded: the same intervals


def test_the_pairwise_improvement_is_the_mann_whitney_probability_averaged_over_scenarios():
    rng = np.random.default_rng(3)
    a = {("a", sc, s): float(v) for sc in ("ring4", "star6") for s, v in enumerate(rng.normal(60, 5, 5))}
    b = {("b", sc, s): float(v) for sc in ("ring4", "star6") for s, v in enumerate(rng.normal(55, 5, 5))}
    scores = {**a, **b, ("b", "grid9", 0): 1.0}  # grid9: b alone, left out
    p, lo, hi = aggregate.improvement(scores, "a", "b")
    by_hand = []
    for sc in ("ring4", "star6"):
        x = np.array([a[("a", sc, s)] for s in range(5)])
        y = np.array([b[("b", sc, s)] for s in range(5)])
        by_hand.append(((x[:, None] > y[None]).sum() + 0.5 * (x[:, None] == y[None]).sum()) / 25)
    assert p == pytest.approx(np.mean(by_hand)) and lo <= p <= hi and 0.0 <= lo and hi <= 1.0
    q = aggregate.improvement(scores, "b", "a")
    assert q[0] == pytest.approx(1.0 - p)  # the other way round
    assert aggregate.improvement(scores, "a", "b") == (p, lo, hi)  # seeded: the same interval again
    assert aggregate.improvement(scores, "a", "b", tasks=["ring4"])[0] == pytest.approx(by_hand[0])
    apart = {**a, **{("c", sc, s): v - 100.0 for (_, sc, s), v in a.items()}}
    assert aggregate.improvement(apart, "a", "c") == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"'b' has no score on \['ring4'\].*scores of both rows on every task"):
        aggregate.improvement({**a, ("b", "star6", 0): 1.0}, "a", "b", tasks=["ring4", "star6"])


def test_compare_rows_prints_p_of_a_over_b_from_a_board_s_results(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    a_score, b_score = [60.0 + 3 * s for s in range(4)], [58.0 + 3 * s for s in range(4)]  # overlapping runs
    lines = ["policy,scenario,seed,metric,value,error"]
    for s in range(4):
        lines += [f"a,ring4,{s},score,{a_score[s]},", f"b,ring4,{s},score,{b_score[s]},", f"a,ring4,{s},mean_error_mm,1.0,"]
    (tmp_path / "results.csv").write_text("\n".join(lines) + "\n")
    path = Path(__file__).resolve().parents[2] / "scripts" / "compare_rows.py"
    spec = importlib.util.spec_from_file_location("compare_rows", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main([str(tmp_path), "a", "b", "b", "a"]) == 0
    out = capsys.readouterr().out.splitlines()
    by_hand = sum(float(x > y) for x in a_score for y in b_score) / 16  # 10 of 16 pairs
    assert 0.5 < by_hand < 1.0
    assert out[2].startswith(f"| a | b | {by_hand:.2f} [") and out[3].startswith(f"| b | a | {1 - by_hand:.2f} [")
    assert out[2].endswith("| 64.5 | 62.5 | 1 × 4 |")
    with pytest.raises(SystemExit):
        module.main([str(tmp_path), "a"])
    with pytest.raises(SystemExit):
        module.main([str(tmp_path), "a", "nobody"])
    capsys.readouterr()


def test_rows_without_the_reference_on_a_scenario_aggregate_over_the_rest():
    scores = {("qp_observer", "a", 0): 100.0, ("qp_observer", "a", 1): 101.0, ("x", "a", 0): 80.0, ("x", "a", 1): 90.0,
              ("x", "b", 0): 10.0, ("x", "b", 1): 20.0}
    (a,) = aggregate.aggregate(scores, ["x"], ["a", "b"])
    assert a.tasks == ("a",) and a.mean[0] == pytest.approx(85.0)
    assert aggregate.aggregate(scores, ["nobody"], ["a", "b"]) == []


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if path is None:
        pytest.skip("no headless browser here: .ci/run installs Debian's chromium (apt-get install -y chromium)")
    return path


def _browse(url: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
                           "--virtual-time-budget=5000", *extra, url], capture_output=True, text=True, timeout=120)


def _console(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


def test_the_browser_check_catches_a_page_with_a_script_error(tmp_path):
    page = tmp_path / "bad.html"
    page.write_text("<html><body><script>undefinedFunction();</script></body></html>")
    assert any("Uncaught ReferenceError" in line for line in _console(_browse(page.as_uri(), "--dump-dom").stderr))


@pytest.mark.slow
def test_the_report_page_renders_sorts_and_logs_nothing_in_a_headless_browser(quick, tmp_path):
    page = quick / "index.html"
    text = page.read_text()
    assert not re.search(r"""(src|href)=["'](https?:)?//""", text)  # self-contained: nothing fetched
    assert text.count("data:image/png;base64,") >= len(list((quick / "plots").glob("*.png")))
    tables = text.count('<table class="sortable"')
    data = json.loads((quick / "results.json").read_text())
    for s in data["meta"]["command"]["scenarios"]:
        assert f'id="scenario-{s}"' in text and f'id="scenario-table-{s}"' in text
    assert 'id="provenance"' in text and "zoo/residual_ppo_observer-iiwa" in text
    # the ring4 table sorted by its score column (index 3), descending, through the page's own link form
    done = _browse(page.as_uri() + "#sort=scenario-table-ring4:-3", "--dump-dom")
    assert _console(done.stderr) == [], _console(done.stderr)
    dom = done.stdout
    assert f'data-ready="{tables}"' in dom and 'data-sorted="3:desc"' in dom
    table = dom.split('id="scenario-table-ring4"')[1].split("</table>")[0]
    cells = [re.findall(r"<td>(.*?)</td>", row) for row in table.split("<tr>")[2:]]
    shown = [float(c[3].split(" ")[0]) for c in cells if c[3] != "–"]
    assert len(shown) >= 5 and shown == sorted(shown, reverse=True)
    shot = tmp_path / "page.png"
    _browse(page.as_uri(), f"--screenshot={shot}", "--window-size=1300,2400")
    assert shot.is_file() and shot.stat().st_size > 20_000


def _board(rows: dict[str, list[float]], zero: float = 100.0, ref: list[float] | None = None) -> aggregate.Scores:
    """Scores of rows on one scenario "s" from their per-seed mean errors [mm] (anchors: zero, qp_observer)."""
    results = [_episode("zero", "s", k, zero) for k in range(3)]
    results += [_episode("qp_observer", "s", k, e) for k, e in enumerate(ref or [0.004, 0.004, 0.004])]
    results += [_episode(row, "s", k, e) for row, errs in rows.items() for k, e in enumerate(errs)]
    return aggregate.episode_scores(results)


def test_errors_within_the_resolution_are_ties_and_beyond_it_are_not():
    # 6e-5 mm better on every seed (below 1 µm) is a tie: P = 0.5, not the 1.0 the raw order gives
    scores = _board({"x": [0.004 - 6e-5] * 3})
    assert aggregate.improvement(scores, "x", "qp_observer")[0] == pytest.approx(0.5)
    # 0.5% better at 1 mm (below 1%): a tie too; 3% better: an improvement on every pair
    scores = _board({"x": [0.995] * 3, "y": [0.97] * 3}, ref=[1.0, 1.0, 1.0])
    assert aggregate.improvement(scores, "x", "qp_observer")[0] == pytest.approx(0.5)
    assert aggregate.improvement(scores, "y", "qp_observer")[0] == pytest.approx(1.0)
    assert aggregate.improvement(scores, "qp_observer", "y")[0] == pytest.approx(0.0)
    # the board's aggregate uses the same ties
    found = {a.row: a for a in aggregate.aggregate(_board({"x": [0.004 - 6e-5] * 3}), ["x"], ["s"])}
    assert found["x"].improvement[0] == pytest.approx(0.5)
    # the resolution is what the module says: exactly at it a tie, just past it not
    assert aggregate.tied_improvement(None)(np.array([[1.0]]), np.array([[1.0]])) == 0.5
    s = _board({"at": [0.004 + aggregate.RESOLUTION_MM * 0.999] * 3, "past": [0.004 + aggregate.RESOLUTION_MM * 1.01] * 3})
    assert aggregate.improvement(s, "at", "qp_observer")[0] == pytest.approx(0.5)
    assert aggregate.improvement(s, "past", "qp_observer")[0] == pytest.approx(0.0)


def test_a_group_over_one_run_has_no_interval_and_says_so(tmp_path):
    from coop_marl.benchmark.report import aggregate_section

    results = [_episode("zero", "s", 0, 100.0), _episode("qp_observer", "s", 0, 0.01), _episode("x", "s", 0, 0.5)]
    found = aggregate.aggregate(aggregate.episode_scores(results), ["qp_observer", "x"], ["s"])
    x = next(a for a in found if a.row == "x")
    assert x.runs == 1 and math.isnan(x.iqm[1]) and math.isnan(x.improvement[2])
    text = "\n".join(aggregate_section({"g": found}))
    assert "(one run: no interval)" in text and "[" not in text.split("| x |")[1].split("\n")[0]
    record = aggregate.as_record(x)
    assert record["iqm"][1] is None and json.loads(json.dumps(record))["iqm"][0] == pytest.approx(x.iqm[0])


def test_a_scenario_s_group_follows_what_it_is_not_only_its_tags():
    from coop_marl.task.scenario import load_scenario

    lossy = load_scenario("ring4").with_overrides(name="quiet", tags=["benchmark"], channel={"loss": 0.3})
    assert aggregate.group_of(lossy) == "iiwa: challenge"  # no challenge tag, a lossy channel
    assert aggregate.group_of(load_scenario("ring4")) == "iiwa: nominal"
    assert aggregate.group_of(load_scenario("lossy6")) == "iiwa: challenge"
    assert aggregate.group_of(load_scenario("panda4")) == "panda: nominal"
    late = load_scenario("ring4").with_overrides(events=[{"kind": "delay", "step": 10, "delay": 3}])
    assert aggregate.group_of(late) == "iiwa: challenge"
    assert aggregate.group_of(load_scenario("channel:3")) == "channel: test"
    assert aggregate.group_of(load_scenario("nominal:1004")) == "nominal: train"
    assert aggregate.groups(["ring4", "channel:0", "lossy6", "channel:1"]) == {
        "iiwa: nominal": ["ring4"], "channel: test": ["channel:0", "channel:1"], "iiwa: challenge": ["lossy6"]}


def test_the_generalisation_gap_is_the_train_iqm_minus_the_test_iqm_with_an_interval():
    rng = np.random.default_rng(4)
    train, test, seeds = ["a", "b", "c"], ["d", "e", "f", "g"], range(5)
    scores = {("x", t, s): 100 + rng.normal(0, 3) for t in train for s in seeds}
    scores.update({("x", t, s): 60 + rng.normal(0, 3) for t in test for s in seeds})
    (g,) = aggregate.generalisation(scores, ["x", "nobody"], train, test)
    tr = np.array([[scores[("x", t, s)] for t in train] for s in seeds])
    te = np.array([[scores[("x", t, s)] for t in test] for s in seeds])
    assert g.row == "x" and g.runs == 5
    assert g.train == pytest.approx(stats.trim_mean(tr, 0.25, axis=None)) and g.test == pytest.approx(stats.trim_mean(te, 0.25, axis=None))
    assert g.gap[0] == pytest.approx(g.train - g.test) and g.gap[1] < g.gap[0] < g.gap[2] and g.gap[1] > 25  # clearly above 0
    one = {k: v for k, v in scores.items() if k[2] == 0}
    (g1,) = aggregate.generalisation(one, ["x"], train, test)
    assert g1.runs == 1 and math.isnan(g1.gap[1])
    assert aggregate.family_splits({"channel: test": ["c:0"], "channel: train": ["c:1000"], "faults: test": ["f:0"]}) == {
        "channel": (["c:1000"], ["c:0"])}


@pytest.mark.slow
def test_a_board_on_a_family_s_splits_has_its_gap_and_sums_transfer_up_once_per_row(tmp_path, recwarn):
    from coop_marl.benchmark.html import markdown_tables
    from coop_marl.benchmark.leaderboard import run_leaderboard
    from coop_marl.errors import TransferWarning

    out = tmp_path / "b"
    # nominal:6, a test draw of 3 Pandas: outside the zoo's generalists' envelope (trained on 4–21 arms)
    run_leaderboard(["nominal:6", "nominal:1007", "panda4"], ["qp_observer", "zero", "residual_ppo"], [0, 1], out,
                    max_cycles=15, progress=False, skip_missing_zoo=True)
    assert not [w for w in recwarn if issubclass(w.category, TransferWarning)]  # none per episode
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert set(meta["generalisation"]) == {"nominal"}
    assert {g["row"] for g in meta["generalisation"]["nominal"]} >= {"qp_observer", "zero"}
    assert meta["outside_envelope"] == {"residual_ppo": {"nominal:6": ["3 arms (trained on 4–21)"]}}
    tables = {h: rows for h, _, rows in markdown_tables((out / "leaderboard.md").read_text())}
    assert [r[0] for r in tables["Outside the training envelope"]] == ["residual_ppo"]
    assert "Generalisation — nominal" in tables
    page = (out / "index.html").read_text()
    assert 'id="generalisation"' in page and 'id="envelope"' in page and 'id="versus-base"' in page
    against = tables["Against the base — nominal: test"]
    assert [r[0] for r in against] == ["residual_ppo"] and against[0][1] == "–"  # its base, qp, is not on this board


def test_a_learned_row_against_its_base_pairs_episodes_by_scenario_and_seed():
    tasks, seeds = ["a", "b"], range(5)
    scores = {("base", t, s): 100.0 + s for t in tasks for s in seeds}
    # the row: 10 points above its base on every episode but seed 0 of each task, where it loses 40
    scores.update({("row", t, s): scores[("base", t, s)] + (-40.0 if s == 0 else 10.0) for t in tasks for s in seeds})
    scores.update({("row", "a", 9): -5.0})  # a seed the base lacks: no pair, one episode below zero
    v = aggregate.versus_base(scores, "row", "base", tasks)
    diffs = [-40.0] * 2 + [10.0] * 8
    assert v.p10 == pytest.approx(np.percentile(diffs, 10)) and v.p10 == pytest.approx(-40.0)
    assert v.below_zero == pytest.approx(1 / 11) and v.episodes == 11
    assert v.improvement[0] == pytest.approx(aggregate.improvement(scores, "row", "base", tasks)[0]) and v.improvement[0] < 1
    scratch = aggregate.versus_base(scores, "row", None, tasks)
    assert scratch.improvement is None and scratch.p10 is None and scratch.base == "–"
    assert aggregate.versus_base(scores, "nobody", "base", tasks) is None


def test_a_scenario_s_table_fits_a_laptop_screen(tmp_path):
    """Every column of a scenario's table with its intervals (about 2,090 px wide, side by side)
    within a 1366 px window: the intervals on a line of their own, the headers wrapped."""
    from coop_marl.cli import main

    out = tmp_path / "o"
    assert main(["leaderboard", "--scenarios", "ring4", "--policies", "qp_observer", "zero", "random", "--seeds", "0", "1", "2",
                 "--max-cycles", "30", "--no-progress", "--out", str(out)]) == 0
    done = _browse((out / "index.html").as_uri(), "--dump-dom", "--window-size=1366,900")
    assert _console(done.stderr) == [], _console(done.stderr)
    widest = int(re.search(r'data-widest="(\d+)"', done.stdout).group(1))
    assert 600 < widest <= 1366 - 2 * 16, widest  # within the page's margins: no sideways scrolling
    assert '<span class="ci">[' in done.stdout
