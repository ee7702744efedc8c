"""Output paths checked for writability before the work that fills them starts.

A command that trains for an hour and then cannot write its model or its JSON report loses
the run; these checks run first, so the same mistake costs nothing. They create and remove a
probe file in the target's nearest existing folder, since ``os.access`` answers yes to root
and knows nothing of read-only file systems. Nothing is written to the target itself.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from multiarm_sca.errors import UsageError


class OutputPathError(UsageError):
    """An output path that cannot be written (the message names the option and the reason;
    a usage error: found before any work is done)."""


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe_directory(directory: Path, option: str, target: Path) -> None:
    """Create and remove a file in ``directory`` (os.access is wrong for root and for
    read-only file systems)."""
    try:
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".write-probe-"):
            pass
    except OSError as exc:
        raise OutputPathError(
            f"{option} {target}: cannot write in {directory} ({exc.strerror or exc})"
        ) from None


def check_output_file(path: str | Path, option: str) -> Path:
    """Check that the file ``path`` can be written (created with its missing parent folders,
    or replaced) without writing it; returns it as a Path.

    Raises:
        OutputPathError: naming the option, the path and the reason.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{option} {path}: is a directory, expected a file path")
    base = _existing_ancestor(path.parent)
    if not base.is_dir():
        raise OutputPathError(f"{option} {path}: {base} is not a directory")
    if path.exists():
        try:
            with open(path, "ab"):
                pass
        except OSError as exc:
            raise OutputPathError(
                f"{option} {path}: cannot be written ({exc.strerror or exc})"
            ) from None
    _probe_directory(base, option, path)
    return path


def check_output_dir(path: str | Path, option: str) -> Path:
    """Check that files can be written in the directory ``path`` (existing, or created with
    its missing parents later); returns it as a Path.

    Raises:
        OutputPathError: naming the option, the path and the reason.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputPathError(f"{option} {path}: exists and is not a directory")
    base = _existing_ancestor(path)
    if not base.is_dir():
        raise OutputPathError(f"{option} {path}: {base} is not a directory")
    _probe_directory(base, option, path)
    return path


def check_new_dir(path: str | Path, option: str) -> Path:
    """Check that the directory ``path`` can be created (its nearest existing parent is a
    writable directory); it may exist already (the caller decides what that means)."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise OutputPathError(f"{option} {path}: exists and is not a directory")
        return path
    return check_output_dir(path, option)
