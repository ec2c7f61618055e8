"""The package's exception hierarchy.

Every error a user can cause derives from :class:`CoopMarlError`; messages name the offending
value, what was expected, and how to fix it.
"""

from __future__ import annotations


class CoopMarlError(Exception):
    """Base class of every error raised by coop_marl."""


class ScenarioError(CoopMarlError, ValueError):
    """A scenario file or override is invalid."""


class TopologyError(ScenarioError):
    """A communication graph or informed set is invalid (disconnected, bad edge, ...)."""


class RobotError(CoopMarlError, ValueError):
    """An unknown robot or an invalid robot description."""


class ActionError(CoopMarlError, ValueError):
    """An action passed to ``step`` is malformed (wrong agent, shape, dtype or non-finite)."""


class SeedError(CoopMarlError, ValueError):
    """A seed that numpy's seeding cannot take (negative, or not a whole number)."""


class WorldError(CoopMarlError, RuntimeError):
    """The PyBullet world was used after ``close()`` or could not be built."""


class PolicyError(CoopMarlError, ValueError):
    """An unknown policy name, invalid policy arguments, or a checkpoint that does not fit."""


class TransferWarning(UserWarning):
    """A learned policy is made for an env outside what it was trained on (its training envelope:
    graph degree, arm count, physics, channel, scenario conditions); it runs, but its numbers
    there are a transfer result (``docs/learning.md``)."""
