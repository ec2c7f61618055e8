"""The model zoo shipped with the package: data-only checkpoints loaded by name.

    policy = coop_marl.policies.make("residual_ppo", env)   # the bundled one for env's robot

``coop_marl/zoo/<algorithm>-<robot>/`` holds ``policy.json`` and ``policy.safetensors``
(:mod:`coop_marl.learning.checkpoint`; loading one runs no code from it). Each was trained by
``coop-marl train`` with the package's hyper-parameter file; its ``policy.json`` records on
what (``provenance.trained_on``), with which settings and for how many steps. ``zoo/README.md``
lists them with the commands that made them.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import PolicyError

__all__ = ["ZOO_DIR", "available", "find"]

ZOO_DIR = Path(__file__).resolve().parents[1] / "zoo"


def available() -> dict[tuple[str, str], Path]:
    """(algorithm, robot) → the bundled checkpoint folder."""
    out = {}
    if ZOO_DIR.is_dir():
        for folder in sorted(ZOO_DIR.iterdir()):
            algorithm, sep, robot = folder.name.rpartition("-")
            if sep and (folder / "policy.json").is_file():
                out[(algorithm, robot)] = folder
    return out


def find(algorithm: str, robot: str) -> Path:
    """The bundled checkpoint of ``algorithm`` for ``robot``; PolicyError naming what exists."""
    zoo = available()
    if (algorithm, robot) in zoo:
        return zoo[(algorithm, robot)]
    have = sorted(f"{a} ({r})" for a, r in zoo)
    raise PolicyError(
        f"the model zoo has no {algorithm!r} policy for the {robot}; bundled: {have}. Train one "
        f"(coop-marl train --algorithms {algorithm} --scenarios <a scenario of the {robot}>) and pass its run folder "
        f"({algorithm}=PATH on the command line, path=... in Python)"
    )
