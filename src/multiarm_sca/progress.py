"""Progress bars on stderr for the long commands (``dataset generate``, ``train``,
``simulate``, ``evaluate``, ``pipeline``, ``bench``, ``view --screenshot``).

A bar is shown only when the ``multiarm_sca`` logger is enabled for INFO (the CLI sets it to
INFO by default and to WARNING with ``-q/--quiet``) and the environment variable
``MULTIARM_SCA_PROGRESS`` is not ``0``. Bars write to stderr only, so stdout and every JSON
output stay the same with or without them. tqdm comes with the ``data`` and ``train`` extras;
without it there is no bar. The runtime layer does not use this module; ``sim``, ``bench``,
``learning``, ``viz`` and the commands do.

Quiet by default, detail on ``-v``: a long step draws one bar; the solvers' own lines and
inner bars (``train``'s per-round Newton lines and pass bars) need ``-v``
(:func:`detail_enabled`, :func:`verbosity` gives the learning layer's ``verbose`` level). An
outer loop whose steps draw their own bars (``pipeline``) uses ``lines=True``: one header
line per step instead of a bar.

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
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: the project's logger; its level decides whether bars are shown
LOGGER = "multiarm_sca"
#: set to 0 to hide every bar whatever the logger level
ENV = "MULTIARM_SCA_PROGRESS"


def bars_allowed() -> bool:
    """False when ``MULTIARM_SCA_PROGRESS`` is ``0`` (no bar whatever else asks for one)."""
    return os.environ.get(ENV, "").strip() != "0"


def progress_enabled() -> bool:
    """True when bars should be shown: the ``multiarm_sca`` logger is enabled for INFO and
    ``MULTIARM_SCA_PROGRESS`` is not ``0``."""
    return bars_allowed() and logging.getLogger(LOGGER).isEnabledFor(logging.INFO)


def detail_enabled() -> bool:
    """True with ``-v`` (the ``multiarm_sca`` logger enabled for DEBUG): the solvers' own
    lines and inner bars (e.g. the per-round Newton lines of ``train``) are shown."""
    return logging.getLogger(LOGGER).isEnabledFor(logging.DEBUG)


def verbosity() -> int:
    """0 with ``-q`` (no bar), 1 by default (one bar per long step), 2 with ``-v`` (also the
    solvers' detail): the ``verbose`` argument of the learning functions."""
    if detail_enabled():
        return 2
    return 1 if progress_enabled() else 0


class Progress:
    """One bar (or nothing, when disabled): :meth:`step` names what runs now, :meth:`advance`
    counts finished units."""

    def __init__(
        self,
        total: int | None,
        desc: str,
        unit: str = "step",
        enabled: bool = True,
        scale: bool = False,
        lines: bool = False,
    ):
        """``scale``: counts shown with k/M prefixes (for rows or points). ``lines``: no bar,
        but one line per :meth:`step` (``desc unit k/total: name``, and the time so far), for
        an outer loop whose steps draw bars of their own."""
        self._bar: Any = None
        self._lines = lines and enabled and bars_allowed()
        self._done = 0
        self._total = total
        self._desc, self._unit = desc, unit
        self._t0 = time.perf_counter()
        if enabled and bars_allowed() and not lines:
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
                unit_scale=scale,
                leave=None,  # kept on screen when outermost, removed when nested
            )

    @property
    def shown(self) -> bool:
        """Whether a bar (or, with ``lines``, a line per step) is drawn."""
        return self._bar is not None or self._lines

    def step(self, name: str) -> None:
        """Name the step that runs now (shown after the counts)."""
        if self._bar is not None:
            self._bar.set_postfix_str(name, refresh=True)
        elif self._lines:
            of = f"/{self._total}" if self._total is not None else ""
            elapsed = time.perf_counter() - self._t0
            print(
                f"{self._desc} {self._unit} {self._done + 1}{of}: {name} ({elapsed:.0f} s so far)",
                file=sys.stderr,
                flush=True,
            )

    def advance(self, n: int = 1) -> None:
        """Count ``n`` more finished units."""
        self._done += n
        if self._bar is not None:
            self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


@contextmanager
def progress(
    total: int | None, desc: str, unit: str = "step", scale: bool = False, lines: bool = False
) -> Iterator[Progress]:
    """A :class:`Progress` bar on stderr for ``total`` units (None: unknown), closed on exit;
    a silent one when :func:`progress_enabled` is False. ``lines``: a header line per step
    instead of a bar (see :class:`Progress`)."""
    bar = Progress(total, desc, unit, enabled=progress_enabled(), scale=scale, lines=lines)
    try:
        yield bar
    finally:
        bar.close()
