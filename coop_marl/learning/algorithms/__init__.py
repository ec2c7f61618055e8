"""The learned baselines, one :class:`Algorithm` record each (``docs/extending.md``).

Every module of this package is imported here, so a new algorithm is one module that calls
:func:`register`, plus its section in ``hyperparams.toml``.
"""

from __future__ import annotations

import importlib
import pkgutil

from . import ppo  # noqa: F401  (first: the zoo's algorithms lead every list)
from .base import ALGORITHMS, COMMON_KEYS, Algorithm, get, register

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base":
        importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["ALGORITHMS", "COMMON_KEYS", "Algorithm", "get", "register"]
