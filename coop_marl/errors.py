"""The package's exception hierarchy.

Every error a user can cause derives from :class:`CoopMarlError`; messages name the offending
value, what was expected, and how to fix it.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def nearest(name: object, choices: Iterable[str], prefix: str = "") -> str:
    """`` (did you mean 'x'?)`` for the choice nearest ``name`` when one is close (difflib's
    ratio ≥ 0.6), else ``""``: the hint a message about an unknown name ends with. ``prefix``
    goes before the choice (``"the argument "``)."""
    near = difflib.get_close_matches(str(name), list(choices), n=1)
    return f" (did you mean {prefix}{near[0]!r}?)" if near else ""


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


class EquivalenceError(CoopMarlError, AssertionError):
    """Two ways of making an env gave different transitions (:mod:`coop_marl.equivalence`)."""


class ScenarioWarning(UserWarning):
    """A scenario key that does nothing where it stands (a table key its kind does not read)."""


class TransferWarning(UserWarning):
    """A learned policy is made for an env outside what it was trained on (its training envelope:
    graph degree, arm count, physics, channel, scenario conditions); it runs, but its numbers
    there are a transfer result (``docs/learning.md``)."""
