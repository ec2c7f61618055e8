"""The quick board (the main job) once per session, for the leaderboard's and the report's tests."""

from __future__ import annotations

import pytest

from coop_marl.cli import main as cli


@pytest.fixture(scope="session")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick")
    assert cli(["leaderboard", "--quick", "--out", str(out), "--no-progress"]) == 0
    return out
