"""The one closed-loop step of every simulation and benchmark: the controller's step, then the
explicit Euler integration ``q ← clip(q + dt·q̇, lower, upper)``.

The clip to the position limits removes round-off only: the controller already bounds q̇ so
that one step stays within the limits.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from multiarm_sca.scene import Scene


class ClosedLoopStepper:
    """Steps a controller in closed loop.

    Args:
        scene: the scene (its limits clip the integration).
        controller: an object with ``step(q, xdot_des)`` returning a result with ``qdot``.
        dt: control period [s].
    """

    def __init__(self, scene: Scene, controller: Any, dt: float):
        self.scene = scene
        self.controller = controller
        self.dt = float(dt)
        self._lower, self._upper = scene.lower, scene.upper

    def advance(
        self, q: np.ndarray, xdot_des: np.ndarray, joint: bool = False
    ) -> tuple[np.ndarray, Any, float]:
        """One control period from q: ``(q_next, result of the step, wall time of the step
        call [s])``; ``joint``: ``xdot_des`` is a joint command, filtered
        (``controller.filter``)."""
        t0 = time.perf_counter()
        res = (self.controller.filter if joint else self.controller.step)(q, xdot_des)
        latency = time.perf_counter() - t0
        qdot = np.asarray(res.qdot, dtype=float)
        return np.clip(q + self.dt * qdot, self._lower, self._upper), res, latency
