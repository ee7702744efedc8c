"""What a real-time deployment of the Python control loop does, for the benchmarks: the loop's
thread under ``SCHED_FIFO`` (it preempts every normal task on its core and is not preempted
by them), pinned to one core (its caches are not shared with a migration), the garbage
collector's objects frozen after set-up (``gc.freeze``: a later collection does not walk
them) and the process's memory locked (``mlockall``: no page faults, no swapping).

Each part needs privileges (root, or ``CAP_SYS_NICE`` and ``CAP_IPC_LOCK``); what could not
be done is reported, never faked (:attr:`RealTime.applied`, :attr:`RealTime.refused`).
Linux throttles ``SCHED_FIFO`` tasks to ``sched_rt_runtime_us`` of every
``sched_rt_period_us`` (by default 0.95 s of 1 s), so a busy loop cannot lock up its core.
"""

from __future__ import annotations

import ctypes
import gc
import os
from types import TracebackType

#: mlockall flags (Linux, <sys/mman.h>)
MCL_CURRENT, MCL_FUTURE = 1, 2


def _libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


class RealTime:
    """A context manager that puts the calling thread under real-time settings and restores
    the previous ones on exit.

    Args:
        cpu: the core to pin to (default: the highest-numbered core the process may use);
            None with ``pin=False``: no pinning.
        priority: the ``SCHED_FIFO`` priority (1–99; 50 is a common choice for a controller
            below the kernel's interrupt threads); None: keep the scheduler.
        lock_memory: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` while inside.
        freeze_gc: ``gc.collect()`` then ``gc.freeze()`` on entry (``gc.unfreeze()`` on exit).
        pin: pin to ``cpu`` at all.
    """

    def __init__(
        self,
        cpu: int | None = None,
        priority: int | None = 50,
        lock_memory: bool = True,
        freeze_gc: bool = True,
        pin: bool = True,
    ):
        if priority is not None and not 1 <= int(priority) <= 99:
            raise ValueError(f"SCHED_FIFO priority must be in 1..99, got {priority}")
        self.cpu, self.priority = cpu, priority
        self.lock_memory, self.freeze_gc, self.pin = lock_memory, freeze_gc, pin
        #: what was applied and what was refused (with the reason), after entry
        self.applied: list[str] = []
        self.refused: list[str] = []
        self._affinity: set[int] | None = None
        self._policy: tuple[int, int] | None = None
        self._locked = False

    def __enter__(self) -> RealTime:
        self.applied, self.refused = [], []
        if self.freeze_gc:
            gc.collect()
            gc.freeze()
            self.applied.append("gc.freeze")
        if self.pin and hasattr(os, "sched_setaffinity"):
            self._affinity = os.sched_getaffinity(0)
            cpu = max(self._affinity) if self.cpu is None else int(self.cpu)
            try:
                os.sched_setaffinity(0, {cpu})
                self.applied.append(f"pinned to core {cpu}")
            except OSError as exc:
                self.refused.append(f"affinity to core {cpu}: {exc.strerror}")
        if self.priority is not None and hasattr(os, "sched_setscheduler"):
            self._policy = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(self.priority)))
                self.applied.append(f"SCHED_FIFO {self.priority}")
            except OSError as exc:
                self._policy = None
                self.refused.append(f"SCHED_FIFO: {exc.strerror}")
        if self.lock_memory:
            libc = _libc()
            if libc is None or libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                err = ctypes.get_errno() if libc is not None else 0
                self.refused.append(f"mlockall: {os.strerror(err) if err else 'no libc'}")
            else:
                self._locked = True
                self.applied.append("mlockall")
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._policy is not None:
            policy, prio = self._policy
            os.sched_setscheduler(0, policy, os.sched_param(prio))
            self._policy = None
        if self._affinity is not None:
            os.sched_setaffinity(0, self._affinity)
            self._affinity = None
        if self._locked:
            libc = _libc()
            if libc is not None:
                libc.munlockall()
            self._locked = False
        if self.freeze_gc:
            gc.unfreeze()

    def describe(self) -> str:
        """One line: what is applied, and what was refused."""
        text = ", ".join(self.applied) or "nothing"
        return text + (f" (refused: {'; '.join(self.refused)})" if self.refused else "")
