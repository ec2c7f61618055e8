"""Shared fixtures: small helpers to build worlds from scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from coop_marl.sim.robots import get_robot
from coop_marl.sim.world import World
from coop_marl.task.scenario import Scenario
from coop_marl.task.trajectory import base_transforms


@pytest.fixture
def make_world():
    """Factory: ``make_world(**scenario_fields)`` → (World, Scenario); closed after the test."""
    worlds = []

    def factory(**fields):
        scenario = Scenario.from_dict(fields)
        robot = get_robot(scenario.robot)
        world = World(
            robot,
            base_transforms(scenario, robot),
            scenario.obstacles,
            scenario.physics,
            scenario.dt,
            scenario.dynamics,
        )
        world.reset(np.tile(robot.home, (scenario.num_arms, 1)))
        worlds.append(world)
        return world, scenario

    yield factory
    for w in worlds:
        w.close()
