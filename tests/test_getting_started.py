"""The getting-started page runs as written: its Python blocks in order in one namespace, its
``coop-marl`` commands through the package's command line, in one fresh folder. The quick test
parses every block and runs the first episode; the whole page (a board, a training, an SB3
model, about a minute here) is a slow test."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "getting-started.md"
BLOCK = re.compile(r"^```(python|bash)\n(.*?)^```", re.M | re.S)


def blocks() -> list[tuple[str, str]]:
    return [(m.group(1), m.group(2)) for m in BLOCK.finditer(PAGE.read_text(encoding="utf-8"))]


def commands(code: str) -> list[list[str]]:
    """The ``coop-marl`` commands of a bash block, as argument lists (installs are left out)."""
    found = []
    for line in code.splitlines():
        words = shlex.split(line, comments=True)
        if words and words[0] == "coop-marl":
            found.append(words[1:])
        else:
            assert not words or words[0] == "pip", f"a command the test does not run: {line}"
    return found


def run_command(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    code = "import sys; from coop_marl.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args, "--no-progress"], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_every_block_parses_and_every_command_is_known():
    from coop_marl.cli import _parser

    found = blocks()
    assert [lang for lang, _ in found].count("python") >= 3 and [lang for lang, _ in found].count("bash") >= 3
    for k, (lang, code) in enumerate(found):
        if lang == "python":
            compile(code, f"getting-started.md:block{k}", "exec")
        for args in commands(code) if lang == "bash" else []:
            _parser().parse_args([*args, "--no-progress"])  # a stale flag fails here (argparse exits)


def test_the_first_episode_runs(capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    code = next(code for lang, code in blocks() if lang == "python")
    exec(compile(code, "getting-started.md:episode", "exec"), {})
    assert float(capsys.readouterr().out) < 1e-3  # qp_observer's final error on ring4 [m]


@pytest.mark.slow
def test_the_whole_page_runs(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for k, (lang, code) in enumerate(blocks()):
        if lang == "python":
            exec(compile(code, f"getting-started.md:block{k}", "exec"), namespace)
        for args in commands(code) if lang == "bash" else []:
            done = run_command(args, tmp_path)
            assert done.returncode == 0, (args, done.stderr[-3000:])
    for board in ("board", "board2", "board3"):
        assert (tmp_path / board / "index.html").is_file(), board
    assert (tmp_path / "runs" / "residual_ppo_observer_ring4_s0" / "policy.safetensors").is_file()
    assert (tmp_path / "runs" / "mine" / "policy.json").is_file()
