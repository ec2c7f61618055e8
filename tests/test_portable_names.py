"""Names every system holds: the repository's paths check out on Windows, macOS and Linux, and
:func:`coop_marl.argtypes.portable_name` makes the names of run folders and board plots."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

import coop_marl
from coop_marl.argtypes import NAME_BYTES, RESERVED_NAMES, is_portable, portable_name

ROOT = Path(coop_marl.__file__).resolve().parent.parent
DIGEST = re.compile(r"~[0-9a-f]{10}$")


def windows_problems(path: str) -> list[str]:
    """Why Windows (Git for Windows, NTFS) cannot check out ``path``: one line per bad component."""
    return [f"{path}: component {part!r}" for part in path.split("/") if not is_portable(part)]


def tracked_paths() -> list[str]:
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    done = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"{ROOT} is not a git checkout")
    return [p for p in done.stdout.decode("utf-8", "surrogateescape").split("\0") if p]


def test_every_tracked_path_checks_out_on_windows():
    paths = tracked_paths()
    assert len(paths) > 100  # the listing is the repository's
    bad = [line for p in paths for line in windows_problems(p)]
    assert not bad, f"{len(bad)} tracked paths Windows cannot check out:\n" + "\n".join(bad[:20])


@pytest.mark.parametrize("part", ["a:b", 'say"', "a<b", "a>b", "a|b", "a?b", "a*b", "a\\b", "tab\there", "bell\x07",
                                  "dot.", "space ", "CON", "con", "nul.txt", "Aux.tar.gz", "COM1", "lpt9.log", "COM¹",
                                  "x" * 256, "é" * 128, "", ".", ".."])
def test_the_check_refuses_what_windows_or_a_file_system_refuses(part):
    assert windows_problems(f"results/{part}/config.json") == [f"results/{part}/config.json: component {part!r}"]


@pytest.mark.parametrize("part", ["ring4", "ppo_ring4+star6_s0", "CONSOLE", "COM10", "lpt", "nul_", "a.b", "x" * 255, "é" * 127])
def test_the_check_keeps_what_every_system_holds(part):
    assert windows_problems(f"{part}/x") == []


@pytest.mark.parametrize("text", ["ring4", "ppo_ring4+star6+grid9_s0", "residual_ppo_observer", "a.b-c+d@e", "étoile6"])
def test_a_portable_text_is_its_own_name(text):
    assert portable_name(text) == text


@pytest.mark.parametrize("text, readable", [
    ("nominal:train@iiwa", "nominal-train@iiwa"),
    ("ppo_nominal:train@iiwa+channel:train@iiwa", "ppo_nominal-train@iiwa+channel-train@iiwa"),
    ("a/b\\c", "a-b-c"), ("two words", "two-words"), ("x,y=z", "x-y-z"), ("a~b", "a-b"), ("tab\t", "tab-"),
    ("CON", "_CON"), ("nul.txt", "_nul.txt"), ("lpt1", "_lpt1"), (".hidden", "_.hidden"), ("end.", "end"),
])
def test_an_unportable_text_keeps_its_readable_part_and_ends_with_its_digest(text, readable):
    name = portable_name(text)
    assert is_portable(name) and DIGEST.search(name), name
    assert name[: -len("~0123456789")] == readable


def test_names_are_stable_and_distinct_where_the_texts_are():
    texts = ["channel:train@iiwa", "channel-train@iiwa", "channel_train@iiwa", "channel/train@iiwa", "channel train@iiwa",
             "channel:train@iiwa ", "channel:train@iiwa.", "CON", "_CON", "con", "a~b", "a-b", "a-b~2b60d25823",
             *(f"ring{k}" for k in range(50)), *("+".join(f"channel:{1000 + k}" for k in range(n)) for n in range(1, 60))]
    names = [portable_name(t) for t in texts]
    assert len(set(names)) == len(texts)
    assert names == [portable_name(t) for t in texts]  # the same on every call
    assert portable_name("channel:train@iiwa") == "channel-train@iiwa~b36cf3b7f1"  # and in every process and version


def test_a_long_text_is_cut_to_the_byte_budget_with_its_digest():
    mix = "+".join(f"channel:{1000 + k}" for k in range(40))
    for budget in (NAME_BYTES, 120, 40):
        name = portable_name(mix, budget)
        assert is_portable(name, budget) and len(name.encode()) <= budget and DIGEST.search(name)
        assert name.startswith("channel-1000+channel-1001")
    long_plain = "ring4+" * 60
    assert len(portable_name(long_plain).encode()) == NAME_BYTES and portable_name(long_plain) != portable_name(long_plain + "x")
    wide = "é" * 200  # two bytes each: the cut falls between characters
    name = portable_name(wide)
    assert len(name.encode()) <= NAME_BYTES and name.startswith("é" * 100) and name.encode().decode() == name


def test_every_device_name_of_windows_is_moved_aside():
    for device in RESERVED_NAMES:
        for text in (device, device.lower(), f"{device}.txt", f"{device}.tar.gz"):
            name = portable_name(text)
            assert is_portable(name) and name.startswith("_"), (text, name)


def test_a_budget_too_small_for_the_digest_and_a_non_text_are_refused():
    with pytest.raises(ValueError, match=r"max_bytes = 5; expected at least 12"):
        portable_name("a:b", 5)
    with pytest.raises(TypeError, match=r"expected the text of a name \(a str\), not a \w*Path: pass str"):
        portable_name(Path("a"))
