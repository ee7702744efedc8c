"""Silence what C++ parsers print on the process's standard error (urdfdom writes several
lines there before Pinocchio raises): the project reports the failure in one line instead.
The text is kept, at DEBUG level of the ``multiarm_sca`` logger (``-v``)."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
from collections.abc import Iterator

log = logging.getLogger(__name__)


@contextlib.contextmanager
def c_stderr_silenced(what: str) -> Iterator[list[str]]:
    """Send file descriptor 2 to a temporary file while the block runs (``what`` names the
    call in the DEBUG record of what it printed). Process-wide while it lasts. Yields a list
    that holds, once the block is left, the lines printed (to name the reason of a failure)."""
    printed: list[str] = []
    try:
        fd = sys.__stderr__.fileno() if sys.__stderr__ is not None else 2
        saved = os.dup(fd)
    except (OSError, ValueError):  # no real standard error (embedded): nothing to silence
        yield printed
        return
    with tempfile.TemporaryFile() as sink:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        os.dup2(sink.fileno(), fd)
        try:
            yield printed
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode(errors="replace").strip()
            if text:
                printed.extend(line.strip() for line in text.splitlines() if line.strip())
                log.debug("%s printed: %s", what, text)
