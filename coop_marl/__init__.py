"""coop_marl: a PettingZoo environment of N cooperating redundant arms in one PyBullet world.

    env = coop_marl.parallel_env()            # ParallelEnv of the default scenario "ring4"
    aec = coop_marl.env()                     # the AEC form
    gymnasium.make("coop_marl/CoopArms-v0")   # centralised single-agent form
"""

from __future__ import annotations

from typing import Any

import gymnasium

from .env import CentralizedEnv, CoopArmsEnv, LocalView, parallel_env
from .errors import ActionError, CoopMarlError, RobotError, ScenarioError, TopologyError, WorldError
from .scenario import Scenario, list_scenarios, load_scenario

__version__ = "0.1.0"

__all__ = [
    "ActionError",
    "CentralizedEnv",
    "CoopArmsEnv",
    "CoopMarlError",
    "LocalView",
    "RobotError",
    "Scenario",
    "ScenarioError",
    "TopologyError",
    "WorldError",
    "env",
    "list_scenarios",
    "load_scenario",
    "parallel_env",
]


def env(scenario: str | Scenario = "ring4", render_mode: str | None = None, **overrides: Any):
    """The AEC form of :func:`parallel_env` (PettingZoo convention), order-enforced."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, render_mode=render_mode, **overrides))


if "coop_marl/CoopArms-v0" not in gymnasium.registry:
    gymnasium.register(id="coop_marl/CoopArms-v0", entry_point="coop_marl.env:CentralizedEnv")
