"""Argument types of the ``coop-marl`` command line: each refuses a bad value with a message that
names it and what was expected (argparse turns the message into the command's one-line error);
and the names of what the commands write (:func:`portable_name`: run folders, board plots)."""

from __future__ import annotations

import argparse
import hashlib
import math
import os
from pathlib import Path

__all__ = ["NAME_BYTES", "is_portable", "number", "output_folder", "portable_name", "whole"]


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


#: the bytes a file or folder name may take on Linux, macOS and Windows (UTF-8 on the first two)
NAME_BYTES = 255
#: what stands between a name's readable part and the digest of the text it was made from
DIGEST_MARK = "~"
#: the names Windows keeps for devices, with or without an extension (``CON``, ``nul.txt``, ``COM1``)
RESERVED_NAMES = frozenset({"CON", "PRN", "AUX", "NUL", *(f"{d}{k}" for d in ("COM", "LPT") for k in "123456789¹²³")})
_KEPT = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-+@")


def _kept(ch: str) -> bool:
    """A character a portable name keeps: ASCII letters, digits and ``. _ - + @``, and the
    letters and digits of other scripts (never a separator, a control or a shell's character)."""
    return ch in _KEPT or (ord(ch) > 127 and ch.isalnum())


def is_portable(name: str, max_bytes: int = NAME_BYTES) -> bool:
    """Whether ``name`` can be a file or folder name on Windows, macOS and Linux alike: no
    ``< > : " / \\ | ? *`` or control character, no trailing dot or space, no device name of
    Windows (``CON``, ``AUX.txt``, ``LPT1``, any case), not ``.`` or ``..``, and at most
    ``max_bytes`` bytes in UTF-8."""
    if not name or name in (".", "..") or name[-1] in ". ":
        return False
    if any(ch in '<>:"/\\|?*' or ord(ch) < 32 or ord(ch) == 127 for ch in name):
        return False
    if name.split(".")[0].rstrip(" ").upper() in RESERVED_NAMES:
        return False
    return len(name.encode("utf-8", "surrogatepass")) <= max_bytes


def portable_name(text: str, max_bytes: int = NAME_BYTES) -> str:
    """A folder or file name for ``text`` (a run's name, a scenario's label) that Windows, macOS
    and Linux all accept (:func:`is_portable`), readable and the same on every call.

    ``text`` made of ASCII letters, digits and ``. _ - + @`` (or letters of other scripts) that
    fits in ``max_bytes`` bytes is its own name. Otherwise every other character becomes ``-``, a
    leading dot or a device name of Windows gets a ``_`` before it, the name is cut to fit, and
    ``~`` and ten hex digits of the BLAKE2b digest of the exact ``text`` end it:
    ``nominal:train@iiwa`` → ``nominal-train@iiwa~<digest>``. A name kept as it was never holds
    a ``~``, so distinct texts get distinct names (up to a collision of 40-bit digests).
    """
    if not isinstance(text, str):
        raise TypeError(f"portable_name({text!r}): expected the text of a name (a str), not a "
                        f"{type(text).__name__}: pass str(...) of it")
    digest = hashlib.blake2b(text.encode("utf-8", "surrogatepass"), digest_size=5).hexdigest()
    tail = DIGEST_MARK + digest
    if max_bytes < len(tail) + 1:
        raise ValueError(f"portable_name: max_bytes = {max_bytes}; expected at least {len(tail) + 1} (a character and "
                         f"the digest {tail!r})")
    if all(_kept(ch) for ch in text) and text[:1] != "." and is_portable(text, max_bytes):
        return text
    name = "".join(ch if _kept(ch) else "-" for ch in text)
    if name.startswith(".") or name.split(".")[0].upper() in RESERVED_NAMES:
        name = "_" + name
    room = max_bytes - len(tail)
    while len(name.encode("utf-8")) > room:  # cut at a character, never inside one
        name = name[:-1]
    return name.rstrip(".") + tail
