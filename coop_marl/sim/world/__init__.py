"""The PyBullet world (the only package of coop_marl that talks to PyBullet): :class:`World` in
:mod:`.core`, the clients that step its arms in :mod:`.clients`, PyBullet itself in :mod:`.bullet`."""

from .bullet import display_available
from .clients import DEFAULT_ARMS_PER_WORLD, PhysicsClients, interaction_radius, physics_groups
from .core import Proximity, World

__all__ = ["DEFAULT_ARMS_PER_WORLD", "PhysicsClients", "Proximity", "World", "display_available", "interaction_radius",
           "physics_groups"]
