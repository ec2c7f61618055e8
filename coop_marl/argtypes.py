"""Argument types of the ``coop-marl`` command line: each refuses a bad value with a message that
names it and what was expected (argparse turns the message into the command's one-line error)."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

__all__ = ["number", "output_folder", "whole"]


def whole(minimum: int):
    """An ``int`` type refusing anything but a whole number >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= {minimum}")
        return value

    parse.__name__ = f"whole number >= {minimum}"
    return parse


def number(minimum: float | None = None):
    """A finite ``float`` type (> ``minimum`` when given)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or (minimum is not None and value <= minimum):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number" + (f" > {minimum}" if minimum is not None else ""))
        return value

    parse.__name__ = "number"
    return parse


def output_folder(path: str | Path, flag: str = "--out") -> Path:
    """The folder ``path`` made (with its parents) and checked writable before a command spends
    any time: a path that cannot be one is a :class:`~coop_marl.errors.CoopMarlError` naming
    ``flag`` and the path, not an ``OSError`` after the work."""
    from .errors import CoopMarlError

    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise CoopMarlError(f"{flag} {str(folder)!r} is a file; expected a folder to write to: give another path")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CoopMarlError(f"{flag} {str(folder)!r}: the folder cannot be made ({e.strerror}); give a folder you can write to") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CoopMarlError(f"{flag} {str(folder)!r}: the folder is not writable; give a folder you can write to")
    return folder
