"""Every file the project writes goes through :func:`atomic_write`: a temporary file in the
target's folder, flushed and synced, then renamed over the target. A failed write (a full
disk, a folder that cannot be written, an interruption) leaves the target as it was (absent or
its old content) and no temporary file behind, and an ``OSError`` becomes one
:class:`FileWriteError` naming the path, which the CLI prints as one line (exit status 1).

:func:`check_free_space` refuses, before the work that fills a file, a folder with less free
space than the file needs, where that size is known or can be bounded.

Imports only the standard library and the project's base error, so that every layer (the
scene, the runtime, the commands) can use it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from multiarm_sca.scene.errors import MultiarmScaError

#: free space always left on top of a file's own size [bytes] (file system metadata, zip
#: directories, a little headroom)
SPACE_MARGIN = 1 << 20


class FileWriteError(MultiarmScaError, OSError):
    """A file cannot be written (no space left, no permission, not a folder...).

    Attributes:
        path: the file that was to be written.
        reason: what went wrong (``no space left on device``, ``Permission denied``...).
    """

    def __init__(self, path: str | Path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"cannot write {path}: {reason}")

    def __str__(self) -> str:  # OSError's own __str__ would show (errno, strerror)
        return f"cannot write {self.path}: {self.reason}"

    def __reduce__(self):
        return (type(self), (self.path, self.reason))


def os_reason(exc: OSError) -> str:
    """The short reason of an OSError (``no space left on device`` for ENOSPC)."""
    if exc.errno == errno.ENOSPC:
        return "no space left on device"
    if exc.errno == errno.EDQUOT:
        return "disk quota exceeded"
    return exc.strerror or str(exc) or type(exc).__name__


def _existing_folder(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def free_bytes(folder: str | Path) -> int | None:
    """Free space [bytes] available to this user in ``folder`` (or its nearest existing
    ancestor), or None if the file system does not say."""
    try:
        st = os.statvfs(_existing_folder(Path(folder)))
    except (OSError, AttributeError):
        return None
    return int(st.f_bavail) * int(st.f_frsize)


def check_free_space(path: str | Path, size: int, what: str | None = None) -> None:
    """Refuse to start writing ``size`` bytes to the file ``path`` when its folder has less
    free space than that (plus :data:`SPACE_MARGIN`).

    Raises:
        FileWriteError: naming the path, the size needed and the space free.
    """
    path = Path(path)
    free = free_bytes(path.parent)
    need = int(size) + SPACE_MARGIN
    if free is not None and free < need:
        raise FileWriteError(
            path,
            f"{what or 'it'} needs about {_mb(need)} and {_existing_folder(path.parent)} has "
            f"{_mb(free)} free (no space left on device)",
        )


def _mb(n: int) -> str:
    return f"{n / 1e6:.3g} MB"


def _remove(path: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


@contextlib.contextmanager
def atomic_write(
    path: str | Path, mode: str = "wb", *, size: int | None = None, encoding: str | None = None
) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on a normal exit it is synced and
    renamed to ``path`` (replacing it), on any error removed.

    Args:
        path: the file to write; missing parent folders are created.
        mode: ``"wb"`` or ``"w"`` (text, ``encoding`` default UTF-8).
        size: the number of bytes about to be written, if known: checked against the free
            space first (:func:`check_free_space`).

    Raises:
        FileWriteError: the folder cannot be created or written, or the disk is full; the
            target is unchanged and no temporary file is left.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write writes whole files: mode 'w' or 'wb', got {mode!r}")
    path = Path(path)
    if size is not None:
        check_free_space(path, size)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise FileWriteError(path, os_reason(exc)) from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # as a plain open() would (mkstemp makes it 0600)
        text = mode == "w"
        with os.fdopen(fd, mode, encoding=(encoding or "utf-8") if text else None) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        if isinstance(exc, FileWriteError):
            raise
        raise FileWriteError(path, os_reason(exc)) from None
    except BaseException:
        _remove(tmp)
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (free space checked first). Returns the path."""
    with atomic_write(path, "wb", size=len(data)) as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (free space checked first)."""
    return write_bytes(path, text.encode("utf-8"))


def write_npz(path: str | Path, arrays: dict[str, Any], compressed: bool = False) -> Path:
    """Write ``arrays`` as an ``.npz`` archive at ``path`` (exactly that name: no suffix is
    added), built in memory first so that its size is checked against the free space, then
    written atomically."""
    import io

    import numpy as np

    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig`` (matplotlib) to ``path`` atomically, in the format of its suffix; the
    figure is closed afterwards, written or not."""
    import io

    import matplotlib.pyplot as plt

    path = Path(path)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **kwargs)
    finally:
        plt.close(fig)
    return write_bytes(path, buf.getvalue())
