"""Argument types of the ``coop-marl`` command line: each refuses a bad value with a message that
names it and what was expected (argparse turns the message into the command's one-line error)."""

from __future__ import annotations

import argparse
import math

__all__ = ["number", "whole"]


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
