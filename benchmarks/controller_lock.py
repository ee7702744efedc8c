"""Cost of the lock that serialises the calls of a shared ``SelfCollisionController``.

Two measurements in the same run: the wrapper of the controller's public methods
(``_serialised``: an uncontended ``threading.Lock`` and the call through ``functools.wraps``)
on a method that does nothing, against the same method called directly (best of 5 × 200 000
calls); and one step of the probe's controller (panda-pair, ``NearField``, twists, at home)
compiled and in Python, median of 20 blocks of 200 steps, locked and unlocked
(``step.__wrapped__``) in alternating blocks.

    .venv/bin/python benchmarks/controller_lock.py
"""

from __future__ import annotations

import threading
import time
import timeit

import numpy as np

from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.runtime.controller import _serialised
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import load_scene

TWIST = np.array([[0.05, 0.0, 0.02, 0.0, 0.0, 0.1], [-0.05, 0.01, 0.0, 0.0, 0.1, 0.0]])


class _Probe:
    def __init__(self) -> None:
        self._lock = threading.Lock()

    def plain(self, q: object, x: object) -> None:
        return None

    locked = _serialised(plain)


def wrapper_cost(calls: int = 200_000) -> tuple[float, float]:
    """(locked, plain) seconds per call of a no-op method."""
    p = _Probe()
    locked = min(timeit.repeat(lambda: p.locked(1, 2), number=calls, repeat=5)) / calls
    plain = min(timeit.repeat(lambda: p.plain(1, 2), number=calls, repeat=5)) / calls
    return locked, plain


def step_cost(native: bool, blocks: int = 20, steps: int = 200) -> tuple[float, float]:
    """(locked, unlocked) median seconds per step of the probe's controller."""
    scene = load_scene("panda-pair")
    c = SelfCollisionController(scene, [], near_field=NearField(scene), twist=True, native=native)
    raw = type(c).step.__wrapped__
    q = scene.home
    for _ in range(steps):
        c.step(q, TWIST)
    locked, unlocked = [], []
    for _ in range(blocks):
        t = time.perf_counter()
        for _ in range(steps):
            c.step(q, TWIST)
        locked.append((time.perf_counter() - t) / steps)
        t = time.perf_counter()
        for _ in range(steps):
            raw(c, q, TWIST)
        unlocked.append((time.perf_counter() - t) / steps)
    return float(np.median(locked)), float(np.median(unlocked))


def main() -> None:
    locked, plain = wrapper_cost()
    print(f"wrapper + lock: {(locked - plain) * 1e9:.0f} ns per call "
          f"(locked {locked * 1e9:.0f} ns, plain {plain * 1e9:.0f} ns)")  # fmt: skip
    for native in (True, False):
        a, b = step_cost(native)
        print(f"step ({'compiled' if native else 'python'}): locked {a * 1e6:.1f} µs, "
              f"unlocked {b * 1e6:.1f} µs")  # fmt: skip


if __name__ == "__main__":
    main()
