"""The divergence record: a learned row's episode against its base's on the same scenario and seed,
on hand-made error curves, and on a tiny board of known episodes (its section, JSON and stdout)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from coop_marl.benchmark import aggregate, divergence, html, report
from coop_marl.benchmark.leaderboard import divergence_lines, divergence_of, divergence_record
from coop_marl.benchmark.rollout import EpisodeResult, Job

K = 200  # steps of a hand-made episode


def converging(start_mm: float = 20.0, end_mm: float = 0.5) -> list[float]:
    """An error [m] decaying from ``start_mm`` to ``end_mm``, flat over its last half."""
    k = np.arange(K)
    return list(1e-3 * (end_mm + (start_mm - end_mm) * np.exp(-k / 15.0)))


def growing(from_mm: float = 5.0, to_mm: float = 50.0) -> list[float]:
    """An error [m] flat at ``from_mm`` over its first three quarters, then rising linearly to ``to_mm``."""
    e = np.full(K, from_mm)
    e[3 * K // 4:] = np.linspace(from_mm, to_mm, K - 3 * K // 4)
    return list(1e-3 * e)


def flat(mm: float) -> list[float]:
    return [1e-3 * mm] * K


def ep(row: str, curve: list[float], scenario: str = "ring4", seed: int = 0, **metrics) -> EpisodeResult:
    values = dict(team_return=-1.0, final_error_mm=1e3 * curve[-1], mean_error_mm=1e3 * float(np.mean(curve)), mean_mu=0.1,
                  min_distance_mm=math.inf, violations=0.0, links=4.0, messages=1.0, bytes=100.0, collided=0.0, controller_us=100.0,
                  elastic_rate=0.0, failed_rate=0.0, success=0.0, time_to_formation=math.inf, time_in_formation=0.0) | metrics
    return EpisodeResult(Job(row, scenario, seed), values, curve, [0.1] * len(curve))


def test_growth_is_the_last_tenth_over_the_first_tenth_of_the_last_quarter():
    curve = [1e-3 * v for v in range(1, 41)]  # 40 steps: the window is the last 10, each end one step
    assert divergence.growth(curve) == pytest.approx(40 / 31)
    assert divergence.rise_mm(curve) == pytest.approx(9.0)
    curve = list(1e-3 * np.arange(1.0, 401.0))  # 400: the window the last 100, each end 10 steps
    assert divergence.growth(curve) == pytest.approx(np.mean(np.arange(391, 401)) / np.mean(np.arange(301, 311)))
    assert divergence.growth([0.0, 0.0]) == 1.0 and divergence.growth([0.0, 1e-3]) == math.inf
    assert math.isnan(divergence.growth([1e-3]))


def test_a_growing_learned_error_against_a_converging_base_is_flagged():
    d = divergence.divergence(ep("residual_ppo", growing()), ep("qp", converging()))
    assert d.growth > divergence.GROWING and d.base_growth <= divergence.STEADY
    assert d.growing and d.above_base and d.flagged  # 50 mm against 0.5 mm: both
    d = divergence.divergence(ep("residual_ppo", growing(0.4, 0.8)), ep("qp", flat(0.6)))
    assert d.growing and not d.above_base and d.flagged  # growing ×2, ending within 2× the base's


def test_both_converging_is_not_flagged_nor_growing_where_the_base_grows_too():
    d = divergence.divergence(ep("residual_ppo", converging(30.0, 0.6)), ep("qp", converging()))
    assert not d.growing and not d.above_base and not d.flagged
    d = divergence.divergence(ep("residual_ppo", growing(0.4, 0.8)), ep("qp", growing(0.4, 0.7)))
    assert not d.growing and not d.flagged  # the base's error grows as well: not the learned row's failure


def test_a_growth_within_the_floor_does_not_flag():
    d = divergence.divergence(ep("residual_ppo", growing(0.01, 0.05)), ep("qp", flat(0.02)))
    assert d.growth > divergence.GROWING and not d.growing  # ×5, but a rise of 0.04 mm


def test_a_final_error_above_twice_the_base_flags_above_the_floor_only():
    d = divergence.divergence(ep("residual_ppo", flat(2.5)), ep("qp", flat(1.0)))
    assert d.above_base and not d.growing and d.flagged
    assert (d.final_error_mm, d.base_final_error_mm) == pytest.approx((2.5, 1.0))
    d = divergence.divergence(ep("residual_ppo", flat(0.025)), ep("qp", flat(0.01)))
    assert not d.above_base and not d.flagged  # 2.5× as well, but 0.015 mm apart: below what an arm repeats
    d = divergence.divergence(ep("residual_ppo", flat(1.9)), ep("qp", flat(1.0)))
    assert not d.flagged


def test_episodes_pair_by_scenario_and_seed():
    results = [
        ep("residual_ppo", growing(), "star6", 0), ep("residual_ppo", growing(), "star6", 1),
        ep("qp", growing(4.0, 45.0), "star6", 0), ep("qp", converging(), "star6", 1),  # the base grows on seed 0 only
        ep("residual_ppo", flat(3.0), "ring4", 0), ep("residual_ppo", flat(3.0), "ring4", 1),
        ep("qp", flat(1.0), "ring4", 0),  # no base episode of seed 1 on ring4: not paired
        ep("qp", flat(2.0), "ring4", 2),
    ]
    found = {(d.scenario, d.seed): d for d in divergence.divergences(results, {"residual_ppo": "qp"})}
    assert sorted(found) == [("ring4", 0), ("star6", 0), ("star6", 1)]
    assert not found[("star6", 0)].flagged  # its own seed's base grows too (and ends near it)
    assert found[("star6", 1)].growing  # against the base's seed 1, which converges
    assert found[("ring4", 0)].above_base and found[("ring4", 0)].base_final_error_mm == pytest.approx(1.0)
    assert divergence.divergences(results, {"residual_ppo": None}) == []


def test_the_board_lists_every_diverging_episode_and_counts_them_per_row(tmp_path):
    results = [ep(p, c, sc, s) for p, c, sc, s in [
        ("qp", converging(), "ring4", 0), ("qp", converging(), "ring4", 1), ("qp", flat(1.0), "star6", 0), ("qp", flat(1.0), "star6", 1),
        ("residual_ppo", growing(), "ring4", 0), ("residual_ppo", converging(), "ring4", 1),
        ("residual_ppo", flat(2.5), "star6", 0), ("residual_ppo", flat(1.2), "star6", 1),
        ("residual_ppo_observer", growing(), "ring4", 0), ("ppo", growing(), "ring4", 0),
    ]]
    rows = ["qp", "residual_ppo", "residual_ppo_observer", "ppo"]
    specs = [(r, None) for r in rows]
    grouped = aggregate.groups(["ring4", "star6"])
    assert list(grouped) == ["iiwa: nominal"]
    diverging = divergence_of(results, rows, specs, grouped)
    record = divergence_record(*diverging)
    meta = {"command": {"seeds": [0, 1]}, "divergence": record}
    report.write_json_csv(results, meta, tmp_path, {}, {(d.row, d.scenario, d.seed): d.flagged for d in diverging[1]})
    report.write_markdown(results, ["ring4", "star6"], rows, tmp_path, diverging=diverging)
    text = (tmp_path / "leaderboard.md").read_text()
    lines = text.split("\n")
    start = lines.index("## Divergence")
    section = lines[start + 4:lines.index("## ring4")]
    assert section == [
        "### Divergence — iiwa: nominal", "",
        "| policy | base | episodes checked | diverging | growing | ending above 2× the base |",
        "|---|---|---:|---:|---:|---:|",
        "| residual_ppo | qp | 4 | 2 | 1 | 2 |",
        "| residual_ppo_observer | qp_observer | base not on the board | – | – | – |",
        "| ppo | – | no base: trained from scratch | – | – | – |", "",
        "### Diverging episodes", "",
        "| policy | base | scenario | seed | growth | base's growth | final error [mm] | base's final error [mm] | why |",
        "|---|---|---|---:|---:|---:|---:|---:|---|",
        "| residual_ppo | qp | ring4 | 0 | 7.04 | 1.00 | 50 | 0.5 | growing and above 2× the base |",
        "| residual_ppo | qp | star6 | 0 | 1.00 | 1.00 | 2.5 | 1 | above 2× the base |", ""]
    saved = json.loads((tmp_path / "results.json").read_text())
    counts = saved["meta"]["divergence"]["groups"]["iiwa: nominal"]
    assert [(c["row"], c["checked"], c["flagged"]) for c in counts] == [("residual_ppo", 4, 2), ("residual_ppo_observer", 0, 0), ("ppo", 0, 0)]
    assert [(f["scenario"], f["seed"]) for f in saved["meta"]["divergence"]["flagged"]] == [("ring4", 0), ("star6", 0)]
    assert saved["meta"]["divergence"]["thresholds"] == divergence.thresholds()
    per_episode = {(r["scenario"], r["seed"]): r["value"] for r in saved["records"] if r["metric"] == "diverged"}
    assert per_episode == {("ring4", 0): 1.0, ("ring4", 1): 0.0, ("star6", 0): 1.0, ("star6", 1): 0.0}
    assert divergence_lines(record) == ["divergence: residual_ppo diverges from its base qp on 2 of 4 episodes (1 growing, 2 "
                                        "ending above 2× the base's final error; the page's 'Divergence' lists them)"]
    page = html.write_html(tmp_path, ["ring4", "star6"], meta).read_text()
    assert '<h2 id="divergence">Divergence</h2>' in page and "Diverging episodes" in page


def test_a_board_where_nothing_diverges_says_so_and_prints_nothing():
    results = [ep("qp", converging()), ep("residual_ppo", converging(25.0, 0.6))]
    diverging = divergence_of(results, ["qp", "residual_ppo"], [("qp", None), ("residual_ppo", None)], {"g": ["ring4"]})
    assert report.divergence_section(*diverging)[-2:] == ["No episode diverges from its base's.", ""]
    assert divergence_lines(divergence_record(*diverging)) == []
    assert report.divergence_section({}, []) == []  # no learned row: no section
