"""Argument types shared by the commands (parsed before any heavy import).

Numbers are checked where they enter (argparse ``type=``): a bad value becomes a usage error
naming the option and the value (``argument --gamma: must be a finite number > 0, got 'nan'``)
instead of a traceback or a NaN result. Output paths are checked by :mod:`multiarm_sca.outputs`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def arm_pair(text: str) -> list[str | int]:
    """``--pair a,b``: two arm names or indices, checked against the scene later
    (:meth:`multiarm_sca.scene.Scene.arm_pair`)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise argparse.ArgumentTypeError(f"expected two arms 'a,b', got '{text}'")
    return [int(p) if p.isdigit() else p for p in parts]


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got '{text}'") from None


def _real(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got '{text}'") from None


def positive_int(text: str) -> int:
    """An integer ≥ 1."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got '{text}'")
    return value


def count(text: str) -> int:
    """An integer ≥ 1, also written as an integral number in scientific notation ("5.4e6")."""
    try:
        value = int(text)
    except ValueError:
        real = _real(text)
        if not (math.isfinite(real) and real == int(real)):
            raise argparse.ArgumentTypeError(f"must be a whole number, got '{text}'") from None
        value = int(real)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got '{text}'")
    return value


def non_negative_int(text: str) -> int:
    """An integer ≥ 0 (e.g. a seed)."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got '{text}'")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _real(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got '{text}'")
    return value


def non_negative_float(text: str) -> float:
    """A finite number ≥ 0 (e.g. a margin [m])."""
    value = _real(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got '{text}'")
    return value


def fraction(text: str) -> float:
    """A number in [0, 1)."""
    value = _real(text)
    if not (0.0 <= value < 1.0):
        raise argparse.ArgumentTypeError(f"must be a fraction in [0, 1), got '{text}'")
    return value


def open_fraction(text: str) -> float:
    """A number in (0, 1)."""
    value = _real(text)
    if not (0.0 < value < 1.0):
        raise argparse.ArgumentTypeError(f"must be a fraction in (0, 1), got '{text}'")
    return value


def bounded_int(low: int, high: int) -> Callable[[str], int]:
    """An integer in [low, high]."""

    def parse(text: str) -> int:
        value = _integer(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be an integer in [{low}, {high}], got '{text}'")
        return value

    parse.__name__ = f"integer in [{low}, {high}]"
    return parse
