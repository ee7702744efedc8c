"""Argument types shared by the commands: numbers checked where they enter (argparse ``type=``).

A bad value becomes an argparse usage error naming the option and the value (``argument
--gamma: must be a finite number > 0, got 'nan'``) instead of a traceback or a NaN result.
Output paths are checked by :mod:`multiarm_sca.outputs`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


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
