"""Scenario families: deterministic, validated draws by seed, the laws honoured, published test
splits disjoint from the train split, and bad family files refused by name."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap

import pytest

from coop_marl.errors import ScenarioError, ScenarioWarning
from coop_marl.task.family import ATTEMPTS, list_families, load_family
from coop_marl.task.scenario import load_scenario, split_names

BUNDLED = ("nominal", "channel", "faults")


def test_three_families_are_bundled_each_with_a_test_split_of_24_disjoint_from_train():
    assert set(BUNDLED) <= set(list_families())
    for name in BUNDLED:
        fam = load_family(name)
        assert len(fam.test) >= 24
        assert fam.train_from > max(fam.test)
        assert not set(fam.test) & set(fam.train(500))
        names = split_names(f"{name}:test")
        scenarios = [load_scenario(n) for n in names]
        assert [s.name for s in scenarios] == names
        assert all({"family", name, "test"} <= set(s.tags) for s in scenarios)
        assert all(set(s.tags) >= {"train"} for s in map(load_scenario, split_names(f"{name}:train", 3)))
        assert len({s.digest() for s in scenarios}) == len(scenarios)  # 24 different scenarios


def _digests(names: list[str]) -> list[str]:
    return [load_scenario(n).digest() for n in names]


def test_a_draw_is_the_same_in_another_process_with_another_hash_seed():
    names = [f"{f}:{s}" for f in BUNDLED for s in (0, 7, 1003)]
    code = f"import json; from coop_marl.task.scenario import load_scenario; print(json.dumps([load_scenario(n).digest() for n in {names!r}]))"
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    assert json.loads(out) == _digests(names)


def test_the_laws_are_honoured_over_the_train_split():
    draws = [load_scenario(n) for n in split_names("channel:train", 120)]
    delays = {s.channel.delay for s in draws}
    assert delays <= set(range(11)) and len(delays) >= 8
    assert {s.robot for s in draws} == {"iiwa", "panda"}
    assert {s.topology.kind for s in draws} == {"ring", "line", "star", "random"}
    assert all(4 <= s.num_arms <= 8 and len(s.informed) == 1 for s in draws)
    assert all(15.0 <= s.reference.period <= 40.0 for s in draws)
    assert all(s.channel.quantum in (0.0, 1e-5, 1e-4) and s.channel.period in (1, 2, 3, 5) for s in draws)
    # per_arm: the layout radius grows with the arm count, within its law times N
    assert all(0.3 * s.num_arms <= s.layout.radius <= 0.42 * s.num_arms for s in draws)
    # a key its drawn kind does not read is left at its default (no idle-key warning, no hidden value)
    assert all(s.topology.p == 0.3 for s in draws if s.topology.kind != "random")
    assert any(s.topology.p != 0.3 for s in draws if s.topology.kind == "random")
    changes = [s for s in draws if s.events]
    assert 0.3 < len(changes) / len(draws) < 0.7  # probability 0.5
    assert all(e.kind == "channel" and 4.0 <= e.time <= 10.0 and e.channel.delay <= 10 for s in changes for e in s.events)


def test_the_faults_family_draws_events_on_the_drawn_graph_and_undoes_link_drops():
    draws = [load_scenario(n) for n in split_names("faults:train", 60)]
    kinds = {e.kind for s in draws for e in s.events}
    assert {"leave", "link_down", "link_up", "noise", "informed"} <= kinds
    assert {s.physics for s in draws} == {"kinematic", "dynamic"}
    for s in draws:
        downs = [e for e in s.events if e.kind == "link_down"]
        ups = [e for e in s.events if e.kind == "link_up"]
        assert [d.edge for d in downs] == [u.edge for u in ups]
        assert all(2.0 <= u.time - d.time <= 6.0 for d, u in zip(downs, ups))
        for e in s.events:
            if e.kind == "leave":
                assert e.arm not in s.informed


def _family(tmp_path, body: str, name: str = "mine"):
    path = tmp_path / f"{name}.toml"
    path.write_text(textwrap.dedent(body))
    return path


def test_an_invalid_draw_is_drawn_again_and_says_which_attempt(tmp_path):
    # a layout radius that puts the bases of 6 arms closer than two base radii in about half the draws
    path = _family(tmp_path, """
        base = "ring4"
        [splits]
        test = [0]
        train_from = 1  # every seed drawn here in a split
        [laws]
        num_arms = 6
        "layout.radius" = { uniform = [0.1, 0.6] }
    """)
    draws = [load_scenario(f"{path}:{seed}") for seed in range(30)]
    attempts = [int(s.description.rsplit("attempt ", 1)[1].rstrip(")")) for s in draws]
    assert any(a > 0 for a in attempts) and any(a == 0 for a in attempts)
    assert all(s.layout.radius >= 0.3 for s in draws)  # 6 bases 2r apart need r >= 2·0.15 m


def test_a_seed_with_no_valid_attempt_is_an_error_naming_the_family_seed_and_reason(tmp_path):
    path = _family(tmp_path, """
        base = "ring4"
        [splits]
        test = [0]
        train_from = 1
        [laws]
        "layout.radius" = { uniform = [0.01, 0.05] }
    """)
    with pytest.raises(ScenarioError, match=rf"family 'mine'.*seed 3 gave no valid scenario in {ATTEMPTS} attempts.*closer than two base radii"):
        load_scenario(f"{path}:3")


@pytest.mark.parametrize("body, message", [
    ("base = 'ring4'\n[splits]\ntest = [0]\ntrain_from = 10\n[lawz]\n", r"unknown key 'lawz' \(did you mean 'laws'\?\)"),
    ("base = 'ring4'\n[splits]\ntest = [0, 20]\ntrain_from = 10\n", r"train_from = 10 must be .* above every test seed \(the largest is 20\)"),
    ("base = 'ring4'\n[splits]\ntest = [0]\n", r"expected test = \[seeds...\].*train_from"),
    ("base = 'ring4'\n[splits]\ntest = [0]\ntrain_from = 10\n[laws]\nnum_arms = { uniform = [5, 3] }\n", r"laws.num_arms: uniform = \[5, 3\]; expected \[lo, hi\] with lo <= hi"),
    ("base = 'ring4'\n[splits]\ntest = [0]\ntrain_from = 10\n[laws]\nnum_arms = { unifrom = [3, 5] }\n",
     r"'unifrom' is no law \(did you mean 'uniform'\?\); a law is a table with one of"),
    ("base = 'ring4'\n[splits]\ntest = [0]\ntrain_from = 10\n[laws]\nrobot = { choice = ['iiwa'], per_arm = true }\n", r"mean nothing for a 'choice' law"),
    ("base = 'ring4'\n[splits]\ntest = [0]\ntrain_from = 10\n[[events]]\nkind = 'leave'\nprobability = 2\n", r"events\[0\].probability = 2 must be a probability"),
])
def test_a_bad_family_file_is_refused_with_the_key_and_the_fix(tmp_path, body, message):
    path = _family(tmp_path, body)
    with pytest.raises(ScenarioError, match=message):
        load_family(path)


def test_a_drawn_key_the_scenario_lacks_is_the_scenario_validations_error(tmp_path):
    path = _family(tmp_path, "base = 'ring4'\n[splits]\ntest = [0]\ntrain_from = 10\n[laws]\n'channel.dealy' = { int = [0, 3] }\n")
    with pytest.raises(ScenarioError, match=r"'dealy' \(did you mean 'delay'\?\)"):
        load_scenario(f"{path}:0")


def test_a_split_is_not_one_scenario_and_an_unknown_family_names_the_nearest():
    with pytest.raises(ScenarioError, match=r"test split of family 'channel', not one scenario.*--scenarios channel:test"):
        load_scenario("channel:test")
    with pytest.raises(ScenarioError, match=r"unknown scenario family 'chanel' \(did you mean 'channel'\?\)"):
        load_scenario("chanel:3")
    with pytest.raises(ScenarioError, match=r"family 'channel' is version 0; ask for channel:3-v0"):
        load_scenario("channel:3-v4")
    assert load_scenario("channel:3-v0") is load_scenario("channel:3")


def test_scenario_show_prints_a_draw(capsys):
    from coop_marl.cli import main

    assert main(["scenario", "show", "channel:17"]) == 0
    shown = json.loads(capsys.readouterr().out)
    drawn = json.loads(json.dumps(load_scenario("channel:17").to_dict()))
    assert shown["name"] == "channel:17" and shown == drawn


def test_the_schema_covers_family_files_from_the_tables_the_module_validates_with():
    from coop_marl.task import family, schema

    md = schema.markdown()
    section = md.split("## family files")[1].split("\n## ")[0]
    assert all(f"`{k}`" in section for k in (*family.TOP_KEYS, *family.OBSTACLE_KEYS, *family.EVENT_KEYS))
    assert all(f"{{ {law} = ... }}" in section for law in family.LAWS)


def test_the_board_takes_a_split_as_its_draws():
    from coop_marl.benchmark.leaderboard import resolve_scenarios
    from coop_marl.errors import CoopMarlError

    assert resolve_scenarios(["channel:test"], False) == [f"channel:{s}" for s in load_family("channel").test]
    train = resolve_scenarios(["nominal:train", "ring4"], False)
    assert train[:24] == [f"nominal:{1000 + k}" for k in range(24)] and train[24:] == ["ring4"]
    with pytest.raises(CoopMarlError, match=r"--scenarios chanel:test: unknown scenario family 'chanel' \(did you mean 'channel'\?\)"):
        resolve_scenarios(["chanel:test"], False)


BAD_NAMES = [
    ("chanel:test", r"unknown scenario family 'chanel' \(did you mean 'channel'\?\): 'chanel:test' may be 'channel:test'"),
    ("channel:-1", r"'channel:-1': seed -1 is negative; a seed is a whole number >= 0 \(the test split is seeds 0–23"),
    ("channel:test[30]", r"a split takes no index \(\[30\]\); the test split has 24 draws"),
    ("channel:test[3]", r"the test split's draw 3 is channel:3"),
    ("channel:3@panda", r"channel:3 draws the iiwa; the test draws with the panda: channel:2, .*channel:train@panda"),
    ("channel:train@ur5", r"family 'channel' draws \['iiwa', 'panda'\], not 'ur5'"),
    ("channel:x", r"'x' is no draw or split of family 'channel'; expected one of: .*FAMILY:train@ROBOT"),
]


@pytest.mark.parametrize("name, message", BAD_NAMES)
def test_one_check_of_a_scenario_name_at_every_door(name, message):
    import coop_marl
    from coop_marl.benchmark.leaderboard import resolve_scenarios
    from coop_marl.errors import CoopMarlError

    with pytest.raises(ScenarioError, match=message):
        coop_marl.parallel_env(name)
    with pytest.raises(ScenarioError, match=message):
        coop_marl.vector_env(name)
    with pytest.raises(CoopMarlError, match=rf"--scenarios {re.escape(name)}: .*{message}"):
        resolve_scenarios([name], False)


@pytest.mark.parametrize("command", [["scenario", "show"], ["leaderboard", "--scenarios"], ["train", "--scenarios"]])
def test_the_command_line_names_a_misspelt_family_s_split(command, capsys):
    from coop_marl.cli import main

    assert main([*command, "chanel:test"]) == 2
    assert "'chanel:test' may be 'channel:test'" in capsys.readouterr().err


def test_a_family_alone_or_misspelt_is_named_with_its_draws_and_splits():
    with pytest.raises(ScenarioError, match=r"'channel' is a family of scenarios, not one; name one draw \(channel:17\), its test split"):
        load_scenario("channel")
    with pytest.raises(ScenarioError, match=r"did you mean the family 'nominal'\? one draw is nominal:17, its test split nominal:test"):
        load_scenario("nominl")
    from coop_marl.benchmark.leaderboard import resolve_scenarios
    from coop_marl.errors import CoopMarlError

    with pytest.raises(CoopMarlError, match=r"'nominl' \(did you mean 'nominal:test'\?\) is neither"):
        resolve_scenarios(["nominl"], False)


def test_a_train_split_is_no_single_env_and_the_test_split_is_never_trained_on(capsys):
    import coop_marl
    from coop_marl.cli import main

    with pytest.raises(ScenarioError, match=r"a new draw every reset, not one scenario: an env of it is "
                                            r"coop_marl.vector_env\('channel:train@iiwa'\), BenchMARL's task"):
        coop_marl.parallel_env("channel:train@iiwa")
    assert main(["train", "--scenarios", "channel:test"]) == 2
    assert "the test split is held out, never trained on; train on channel:train" in capsys.readouterr().err
    assert main(["leaderboard", "--scenarios", "channel:train@iiwa"]) == 2
    assert "the board scores fixed draws: --scenarios channel:train" in capsys.readouterr().err


def test_a_draw_in_neither_split_says_so_and_a_draw_is_described_as_drawn():
    from coop_marl.task import scenario as sc

    sc._UNSPLIT.discard((load_family("channel").source, 24))
    with pytest.warns(ScenarioWarning, match=r"'channel:24' is in neither split of family 'channel' \(the test split is "
                                             r"seeds 0–23, the train split every seed from 1000 on\)"):
        s = load_scenario("channel:24")
    assert s.description.endswith("(draw 24 of family channel, in neither split, attempt 0)")
    # draw 17: no events, no quantum, one message a step; its description says just that
    d = load_scenario("channel:17")
    assert d.events == () and d.channel.quantum == 0 and d.channel.period == 1
    assert d.description == ("7 panda on a random graph, 1 informed; a figure8 reference (period 17 s); channel: delay 9 steps, "
                             "jitter 2 steps, 60% lost; no events (draw 17 of family channel, test split, attempt 0)")
    assert "channel change at 8.7 s" in load_scenario("channel:1").description
