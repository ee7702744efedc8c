"""Progress bars on stderr for the long commands (``simulate``, ``evaluate``, ``pipeline``,
``bench``).

A bar is shown only when the ``multiarm_sca`` logger is enabled for INFO (the CLI sets it to
INFO by default and to WARNING with ``-q/--quiet``) and the environment variable
``MULTIARM_SCA_PROGRESS`` is not ``0``. Bars write to stderr only, so stdout and every JSON
output stay the same with or without them. tqdm comes with the ``data`` and ``train`` extras;
without it there is no bar. The runtime layer does not use this module; ``sim``, ``bench``
and the commands do.

    with progress(total=len(jobs), desc="simulate", unit="episode") as bar:
        for job in jobs:
            bar.step(f"{job.scenario} seed {job.seed}")   # names the current step
            run(job)
            bar.advance()
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: the project's logger; its level decides whether bars are shown
LOGGER = "multiarm_sca"
#: set to 0 to hide every bar whatever the logger level
ENV = "MULTIARM_SCA_PROGRESS"


def progress_enabled() -> bool:
    """True when bars should be shown: the ``multiarm_sca`` logger is enabled for INFO and
    ``MULTIARM_SCA_PROGRESS`` is not ``0``."""
    if os.environ.get(ENV, "").strip() == "0":
        return False
    return logging.getLogger(LOGGER).isEnabledFor(logging.INFO)


class Progress:
    """One bar (or nothing, when disabled): :meth:`step` names what runs now, :meth:`advance`
    counts finished units."""

    def __init__(self, total: int | None, desc: str, unit: str = "step", enabled: bool = True):
        self._bar: Any = None
        if enabled:
            try:
                from tqdm import tqdm
            except ModuleNotFoundError:  # an install without the data/train extras: no bar
                return
            self._bar = tqdm(
                total=total,
                desc=desc,
                unit=unit,
                file=sys.stderr,
                dynamic_ncols=True,
                leave=None,  # kept on screen when outermost, removed when nested
            )

    @property
    def shown(self) -> bool:
        """Whether a bar is drawn."""
        return self._bar is not None

    def step(self, name: str) -> None:
        """Name the step that runs now (shown after the counts)."""
        if self._bar is not None:
            self._bar.set_postfix_str(name, refresh=True)

    def advance(self, n: int = 1) -> None:
        """Count ``n`` more finished units."""
        if self._bar is not None:
            self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


@contextmanager
def progress(total: int | None, desc: str, unit: str = "step") -> Iterator[Progress]:
    """A :class:`Progress` bar on stderr for ``total`` units (None: unknown), closed on exit;
    a silent one when :func:`progress_enabled` is False."""
    bar = Progress(total, desc, unit, enabled=progress_enabled())
    try:
        yield bar
    finally:
        bar.close()
