"""Scenario files: loading by name and path, validation errors, overrides, the installed wheel."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from coop_marl.errors import ScenarioError
from coop_marl.task.scenario import Scenario, list_scenarios, load_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_default_scenario_is_ring4():
    s = load_scenario()
    assert (s.id, s.robot, s.num_arms, s.topology.kind, s.informed) == ("ring4-v0", "iiwa", 4, "ring", (0,))
    assert load_scenario("ring4-v0") == s


def test_every_bundled_scenario_loads():
    names = list_scenarios()
    assert "ring4" in names
    for name in names:
        assert load_scenario(name).name == name


def test_unknown_key_lists_the_valid_keys():
    with pytest.raises(ScenarioError, match=r"unknown key 'nmu_arms' \(did you mean 'num_arms'\?\) in scenario; valid keys are \[.*'num_arms'"):
        Scenario.from_dict({"nmu_arms": 3})
    with pytest.raises(ScenarioError, match=r"unknown keys 'colour', 'kapa1' \(did you mean 'kappa1'\?\) in scenario.gains"):
        Scenario.from_dict({"gains": {"kapa1": 1.0, "colour": 2}})  # each unknown key with its own hint
    with pytest.raises(ScenarioError, match=r"in scenario.gains; valid keys are"):
        Scenario.from_dict({"gains": {"cc0": 1.0}})


@pytest.mark.parametrize(
    "data, message",
    [
        ({"num_arms": "four"}, "num_arms must be an integer"),
        ({"dt": -0.1}, "dt = -0.1 must be > 0"),
        ({"gains": {"c0": 60.0}}, r"c0·dt = .* must be < 1"),
        ({"gains": {"kappa2": -1.0}}, "gains.kappa2 = -1.0 must be > 0"),
        ({"physics": "quantum"}, r"expected one of \['kinematic', 'dynamic'\]"),
        ({"informed": []}, "informed set is empty"),
        ({"informed": [5]}, "informed arm 5 does not exist"),
        ({"obstacles": [{"shape": "box", "size": [0.1]}]}, "a box needs 3 positive half extents"),
        ({"layout": {"kind": "explicit", "poses": [[0, 0, 0, 0]]}}, "lists 1 poses for num_arms = 4"),
    ],
)
def test_invalid_values_are_named(data, message):
    with pytest.raises(ScenarioError, match=message):
        Scenario.from_dict(data)


def test_malformed_toml_and_missing_names(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("num_arms = = 3\n")
    with pytest.raises(ScenarioError, match="is not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match=r"unknown scenario 'ring5' \(did you mean 'ring4'\?\); bundled scenarios are"):
        load_scenario("ring5")
    with pytest.raises(ScenarioError, match="ask for that version"):
        load_scenario("ring4-v7")


def test_overrides_route_to_tables_and_validate():
    s = load_scenario("ring4", num_arms=6, topology="star", informed=[0, 3], c0=2.0, reference="static")
    assert (s.num_arms, s.topology.kind, s.informed, s.gains.c0, s.reference.kind) == (6, "star", (0, 3), 2.0, "static")
    with pytest.raises(ScenarioError, match="unknown override 'c9'"):
        load_scenario("ring4", c9=1.0)
    with pytest.raises(ScenarioError, match=r"unknown override 'w_colision' \(did you mean 'w_collision'\?\)"):
        load_scenario("ring4", w_colision=1.0)  # a routed (reward) key is suggested as well
    with pytest.raises(ScenarioError, match="c0·dt"):
        load_scenario("ring4", dt=0.5)


def test_custom_file_by_path(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('name = "mine"\nnum_arms = 2\n[topology]\nkind = "line"\n')
    s = load_scenario(str(f))
    assert (s.name, s.num_arms, s.source) == ("mine", 2, str(f))


@pytest.mark.slow
def test_scenarios_are_found_from_an_installed_wheel(tmp_path):
    """Build the wheel, install it alone into a folder, and load "ring4" by name from there."""
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)],
        check=True,
    )
    wheel = next(dist.glob("coop_marl-*.whl"))
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        check=True,
    )
    code = (
        "import coop_marl.task.scenario as s, sys; sc = s.load_scenario('ring4'); "
        "print(s.__file__); print(sc.source)"
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0].startswith(str(target)) and out[1].startswith(str(target / "coop_marl" / "envs"))


def test_keys_that_do_nothing_where_they_stand_are_errors():
    sphere = {"shape": "sphere", "position": [0.0, 0.0, 0.5]}
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]: \['radius'\] do nothing for motion = 'static' \(the size of a sphere is size = \[radius\]\)"):
        load_scenario("ring4", obstacles=[{**sphere, "radius": 0.1}])
    with pytest.raises(ScenarioError, match=r"\['speed'\] do nothing for motion = 'circle'; they are for motion 'path'"):
        Scenario.from_dict({"obstacles": [{**sphere, "motion": "circle", "speed": 0.2}]})
    s = load_scenario("obstacles6")  # complete dicts of a loaded scenario are fine when overriding
    assert s.with_overrides(max_cycles=5).obstacles == s.obstacles


def test_the_schema_is_generated_from_the_dataclasses():
    import dataclasses

    from coop_marl.specs import GainSpec
    from coop_marl.task import schema

    js = schema.json_schema()
    assert js["additionalProperties"] is False and set(js["properties"]) == {f.name for f in dataclasses.fields(Scenario)} - {"source"}
    gains = js["properties"]["gains"]["properties"]
    assert gains["c0"] == {"type": "number", "default": GainSpec().c0}
    assert js["properties"]["physics"]["enum"] == ["kinematic", "dynamic"]
    md = schema.markdown()
    assert "## `[gains]`" in md and "## `[[obstacles]]`" in md and "| `c0` | float | 5.0 |" in md and "| `iiwa` | 7 |" in md
    assert "| `radius` | float | 1.0 | `circle` |" in md and "| `hub` | int | 0 | `star` |" in md  # the kinds that read a key
    assert "| `feedforward` | bool | false | every |" in md and "| `kind` | \"facing\" \\| \"explicit\" | \"facing\" | – |" in md


def test_the_digest_covers_what_makes_an_episode_and_not_what_describes_it():
    from coop_marl.task.scenario import UNDIGESTED

    ring4 = load_scenario("ring4")
    same = [ring4.with_overrides(description="reworded"), ring4.with_overrides(tags=["other"]),
            ring4.with_overrides(camera={"yaw": 90.0})]
    assert all(s.digest() == ring4.digest() for s in same)
    other = [ring4.with_overrides(c0=9.0), ring4.with_overrides(max_cycles=499), ring4.with_overrides(informed=[1]),
             ring4.with_overrides(name="ring4b")]
    assert all(s.digest() != ring4.digest() for s in other)
    assert ring4.with_overrides(arms_per_world=0).digest() == ring4.digest()
    assert UNDIGESTED == {"source", "description", "tags", "camera", "arms_per_world"}


def test_sizes_that_would_take_gigabytes_are_refused_before_anything_is_built():
    from coop_marl.task.scenario import MAX_ARMS

    with pytest.raises(ScenarioError, match=rf"num_arms = {MAX_ARMS + 1} is more than {MAX_ARMS}"):
        load_scenario("ring4", num_arms=MAX_ARMS + 1)
    with pytest.raises(ScenarioError, match=r"num_arms = 1000000000 is more than"):
        load_scenario("ring4", num_arms=10**9)  # an N×N table of this would be exabytes
    with pytest.raises(ScenarioError, match=r"camera = 100000×240 px"):
        load_scenario("ring4", camera={"width": 100_000})
