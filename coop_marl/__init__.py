"""coop_marl: a PettingZoo environment of N cooperating redundant arms in one PyBullet world.

    env = coop_marl.parallel_env()            # ParallelEnv of the default scenario "ring4"
    aec = coop_marl.env()                     # the AEC form
    gymnasium.make("coop_marl/CoopArms-v0")   # centralised single-agent form
"""

from __future__ import annotations

from typing import Any

import gymnasium

from .env import CentralizedEnv, CoopArmsEnv, parallel_env
from .errors import ActionError, CoopMarlError, PolicyError, RobotError, ScenarioError, SeedError, TopologyError, WorldError
from .task.scenario import Scenario, list_scenarios, load_scenario
from .version import __version__
from .views import LocalView

__all__ = [
    "__version__",
    "ActionError",
    "CentralizedEnv",
    "CoopArmsEnv",
    "CoopMarlError",
    "LocalView",
    "PolicyError",
    "RobotError",
    "Scenario",
    "ScenarioError",
    "SeedError",
    "TopologyError",
    "WorldError",
    "env",
    "list_scenarios",
    "load_scenario",
    "parallel_env",
    "vector_env",
]


def vector_env(scenario: str | Scenario = "ring4", num_envs: int = 1, mode: str = "residual", **kwargs: Any):
    """K copies of a scenario as one SB3 ``VecEnv`` over all their arms (the ``rl`` extra).

    See :func:`coop_marl.learning.vector.vector_env` for the modes and options.
    """
    from .learning.vector import vector_env as make

    return make(scenario, num_envs, mode, **kwargs)


def env(scenario: str | Scenario = "ring4", render_mode: str | None = None, **overrides: Any):
    """The AEC form of :func:`parallel_env` (PettingZoo convention), order-enforced."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, render_mode=render_mode, **overrides))


if "coop_marl/CoopArms-v0" not in gymnasium.registry:
    gymnasium.register(id="coop_marl/CoopArms-v0", entry_point="coop_marl.env:CentralizedEnv")
