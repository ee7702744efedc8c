"""Timing: statistics in µs, timed calls with the garbage collector paused, and a reference of
the host's speed at the moment (this shared host changes speed within seconds, so every table
carries it)."""

from __future__ import annotations

import contextlib
import gc
import os
import time
from collections.abc import Callable, Iterator, Sequence

import numpy as np


def stats_us(samples: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Median, p99 and max of durations [s], in µs."""
    a = np.asarray(samples, dtype=float) * 1e6
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "n": int(a.size),
    }


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Disable Python's garbage collector inside the block (as a control loop should)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def time_calls(fn: Callable[[], object], repeats: int, warmup: int = 3) -> dict[str, float]:
    """Time ``repeats`` calls of ``fn`` (after ``warmup`` calls); µs statistics."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return stats_us(out)


def gamma_and_grad_durations(model, Q: np.ndarray, precision: str | None = None) -> np.ndarray:
    """Durations [s] of ``model.gamma_and_grad(q, precision)`` (check, φ, ∂φ/∂q, Γ, ∇Γ) over
    the configurations Q (after 20 untimed calls)."""
    out = np.empty(len(Q))
    for q in Q[:20]:
        model.gamma_and_grad(q, precision)
    with gc_paused():
        for i, q in enumerate(Q):
            t = time.perf_counter()
            model.gamma_and_grad(q, precision)
            out[i] = time.perf_counter() - t
    return out


def host_reference_us(repeats: int = 2000) -> float:
    """Median time [µs] of a fixed sequence of ten small numpy calls: the speed of this host
    right now. A shared host can change speed within seconds; tables carry this reference so
    that runs can be compared by it."""
    a, b, out = np.ones(14), np.full(14, 2.0), np.empty(14)

    def sequence() -> None:
        for _ in range(5):
            np.multiply(a, b, out=out)
            np.add(out, a, out=out)

    return time_calls(sequence, repeats, warmup=50)["median"]


def load_average() -> str:
    """The 1, 5 and 15 minute load averages, or "n/a" where the system has none."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def machine_note() -> str:
    return (
        f"load average {load_average()} on {os.cpu_count()} cores; "
        f"host reference {host_reference_us():.2f} µs (10 small numpy calls); "
        "gc disabled during the timed loops"
    )
