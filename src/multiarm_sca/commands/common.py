"""What every command shares: the optional extras a command needs, and ``--json PATH|-``.

A command declares the extras it needs with ``parser.set_defaults(extras=("train",))``; the CLI
checks them (:func:`check_extras`) before the command runs, so a robot computer with the
runtime install gets one line naming the extra instead of an ``ImportError`` traceback.
``--help`` never imports anything heavy.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Iterable
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

from multiarm_sca.errors import MissingExtraError

DISTRIBUTION = "multiarm-sca"
#: ``--json -``: the JSON goes to standard output
STDOUT = "-"
#: the stream ``--json -`` writes to; the CLI sets it to the real standard output while it sends
#: the command's human-readable output to standard error
json_stream: TextIO | None = None

_EXTRA = re.compile(r"""extra\s*==\s*["']([^"']+)["']""")
_NAME = re.compile(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)")


@cache
def extra_requirements() -> dict[str, tuple[str, ...]]:
    """Distribution names of each extra, read from the installed package's metadata
    (the ``[project.optional-dependencies]`` of pyproject.toml). Empty if the package is not
    installed (run from a source tree): then nothing is checked."""
    try:
        requires = metadata.requires(DISTRIBUTION) or []
    except metadata.PackageNotFoundError:
        return {}
    out: dict[str, list[str]] = {}
    for req in requires:
        spec, _, marker = req.partition(";")
        extra = _EXTRA.search(marker)
        name = _NAME.match(spec)
        if extra and name and name.group(1) != DISTRIBUTION:
            out.setdefault(extra.group(1), []).append(name.group(1))
    return {k: tuple(v) for k, v in out.items()}


def _installed(name: str) -> bool:
    try:
        metadata.distribution(name)
    except metadata.PackageNotFoundError:
        return False
    return True


def missing_packages(extra: str) -> list[str]:
    """Distributions of ``extra`` that are not installed (empty if all are, or if unknown)."""
    return [n for n in extra_requirements().get(extra, ()) if not _installed(n)]


def check_extras(command: str, extras: Iterable[str]) -> None:
    """Raise :class:`MissingExtraError` for the first of ``extras`` that is not fully
    installed. ``command``: what to call the command in the message (``"multiarm-sca train"``)."""
    for extra in extras:
        missing = missing_packages(extra)
        if missing:
            raise MissingExtraError(command, extra, missing)


def write_json(target: str | Path, data: Any) -> str:
    """Write ``data`` as indented JSON to the file ``target`` (parents created) or, for ``-``,
    to standard output. Returns a description of where it went, for a closing message."""
    text = json.dumps(data, indent=1, default=str)
    if str(target) == STDOUT:
        stream = json_stream or sys.stdout
        stream.write(text + "\n")
        stream.flush()
        return "standard output"
    from multiarm_sca.files import write_text

    return str(write_text(Path(target), text + "\n"))
