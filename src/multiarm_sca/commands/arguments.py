"""The argument layer of the commands: every invalid value is a usage error (exit status 2,
one line), found before any work.

Two kinds of checks, both here:

- a value alone (argparse ``type=``, parsed before any heavy import): a bad value becomes
  argparse's usage error naming the option and the value (``argument --gamma: must be a finite
  number > 0, got 'nan'``) instead of a traceback, a NaN result or a library error;
- values that depend on each other or on what the command loads (the activation distance and
  the margin, a joint vector and the scene): the command calls :func:`usage` or one of the
  ``check_*`` functions, which raise :class:`~multiarm_sca.errors.UsageError`, mapped to exit
  status 2 by the CLI.

Output paths are checked by :mod:`multiarm_sca.outputs`.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from typing import NoReturn

from multiarm_sca.errors import UsageError

#: seeds are integers in [0, SEED_LIMIT) (numpy's SeedSequence takes more, the dataset
#: attributes and the workers' streams not)
SEED_LIMIT = 2**63


def arm_pair(text: str) -> list[str | int]:
    """``--pair a,b``: two arm names or indices, checked against the scene later
    (:meth:`multiarm_sca.scene.Scene.arm_pair`)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise argparse.ArgumentTypeError(f"expected two arms 'a,b', got '{text}'")
    if parts[0] == parts[1]:
        raise argparse.ArgumentTypeError(f"expected two different arms 'a,b', got '{text}'")
    return [int(p) if p.isdigit() else p for p in parts]


def usage(message: str) -> NoReturn:
    """Raise the usage error ``message`` (exit status 2: options that do not go together, or
    a value the loaded scene or data refuse)."""
    raise UsageError(message)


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


def at_least(low: int) -> Callable[[str], int]:
    """A count (as :func:`count`) of at least ``low``."""

    def parse(text: str) -> int:
        value = count(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be at least {low}, got '{text}'")
        return value

    parse.__name__ = f"count >= {low}"
    return parse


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


def seed(text: str) -> int:
    """An integer in [0, 2**63)."""
    value = _integer(text)
    if not 0 <= value < SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2**63), got '{text}'")
    return value


def closed_fraction(text: str) -> float:
    """A number in [0, 1]."""
    value = _real(text)
    if not (0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f"must be a fraction in [0, 1], got '{text}'")
    return value


def bounded_float(low: float, high: float) -> Callable[[str], float]:
    """A number in [low, high]."""

    def parse(text: str) -> float:
        value = _real(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"must be a number in [{low:g}, {high:g}], got '{text}'"
            )
        return value

    parse.__name__ = f"number in [{low:g}, {high:g}]"
    return parse


def json_object(text: str) -> str:
    """The text of a JSON object (``'{"type": "sphere", ...}'``), checked to parse."""
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): '{text}'") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object {{...}}, got '{text}'")
    return text


def numbers(text: str) -> list[float]:
    """Comma-separated finite numbers (``1.0,-0.5,0``)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers, got '{text}'") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"must be finite numbers, got '{text}'")
    return values


def keep_records(text: str) -> str | int:
    """``--keep``: a number of seeds K ≥ 0, ``all`` or ``collided``."""
    if text in ("all", "collided"):
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a number of seeds, 'all' or 'collided', got '{text}'"
        ) from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a number of seeds >= 0, got '{text}'")
    return value


def check_length(option: str, values: Sequence[float], n: int, what: str) -> None:
    """A usage error unless ``values`` has ``n`` entries."""
    if len(values) != n:
        usage(f"{option} has {len(values)} values, {what} needs {n}")


def check_host(host: str, option: str = "--host") -> None:
    """A usage error unless ``host`` resolves to an address this machine can listen on (a
    server on a bad address would otherwise wait in its thread, silently)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (OSError, UnicodeError) as exc:
        usage(f"{option} {host}: not an address or a host name that resolves ({exc})")
    last: OSError | None = None
    for family, kind, proto, _, address in infos:
        try:
            with socket.socket(family, kind, proto) as s:
                s.bind(address)  # port 0: checks the address only
            return
        except OSError as exc:
            last = exc
    usage(f"{option} {host}: cannot listen on it ({last.strerror if last else 'no address'})")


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
