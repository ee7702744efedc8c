"""The benchmark's closed loop: a controller driven along a fixed command from a start near the
constraint level, on sim's :class:`~multiarm_sca.sim.stepper.ClosedLoopStepper`, in blocks so
that several loops can be interleaved."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from multiarm_sca.bench.timing import gc_paused, stats_us
from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.sim.stepper import ClosedLoopStepper

STEP_FIELDS = ("kinematics", "gamma", "qp_update", "solve", "total")
STEP_LABELS = {
    "kinematics": "φ, J, task J",
    "gamma": "Γ + ∇Γ",
    "qp_update": "QP update",
    "solve": "solve",
    "total": "total step",
}


def command(scene, t: float) -> np.ndarray:
    """Desired task velocities [m/s] at time t: a figure per arm (0.3 m/s, 0.25 Hz)."""
    n_arms = len(scene.arms)
    phase = np.arange(n_arms)[:, None] * 2.0
    w = 2 * np.pi * 0.25
    return 0.3 * np.hstack(
        [np.sin(w * t + phase), np.cos(w * t + phase), 0.5 * np.sin(2 * w * t + phase)]
    )


def start_configuration(
    scene, models, n: int = 256, seed: int = 0, level: float = 2.3
) -> np.ndarray:
    """Of ``n`` seeded random configurations, the one whose min Γᵢ is closest above
    ``level`` (free, near the constraint level 2, so that the constraint becomes active on the
    way); the scene's home without models."""
    if not models:
        return scene.home.copy()
    span = scene.upper - scene.lower
    rng = np.random.default_rng(seed)
    Q = rng.uniform(scene.lower + 0.1 * span, scene.upper - 0.1 * span, (n, scene.n_active))
    score = np.min([m.gamma_batch(Q) for m in models], axis=0)
    above = np.where(score > level, score, np.inf)
    return Q[int(np.argmin(above))] if np.isfinite(above).any() else Q[int(np.argmax(score))]


class ClosedLoop:
    """One controller driven in closed loop along :func:`command` from
    :func:`start_configuration`, run in blocks (:meth:`run`) so that several can be
    interleaved; :meth:`result` gives the per-step timings, status counts, Γ range and the
    configurations visited."""

    def __init__(
        self,
        scene,
        models,
        steps: int,
        dt: float = 0.002,
        precision: str = "float32",
        native: bool | None = None,
    ):
        self.scene, self.steps, self.dt = scene, steps, dt
        self.ctrl = SelfCollisionController(
            scene, models, dt=dt, precision=precision, native=native
        )
        self.stepper = ClosedLoopStepper(scene, self.ctrl, dt)
        self.q = start_configuration(scene, models)
        self.times = {f: np.empty(steps) for f in STEP_FIELDS}
        self.cpu = np.empty(steps)  # thread CPU time of the step call: excludes preemption
        self.status: dict[str, int] = {}
        self.gammas = np.empty((steps, len(models)))
        self.Q = np.empty((steps, scene.n_active))
        self.host = np.full(steps, np.nan)  # host reference [µs] taken before each block
        self.done = 0
        for _ in range(20):  # warm-up
            self.ctrl.step(self.q, command(scene, 0.0))

    def run(self, n: int, host_reference: float = float("nan"), period: float = 0.0) -> None:
        """The next ``n`` steps (fewer at the end), garbage collector paused; the steps are
        tagged with ``host_reference``. ``period`` [s] > 0: one step per period (the loop
        sleeps until the next period's start, as a fixed-rate controller does), else back to
        back."""
        scene, advance, dt, q = self.scene, self.stepper.advance, self.dt, self.q
        self.host[self.done : self.done + n] = host_reference
        next_start = time.perf_counter()
        with gc_paused():
            for i in range(self.done, min(self.done + n, self.steps)):
                if period > 0.0:
                    next_start += period
                    pause = next_start - time.perf_counter()
                    if pause > 0.0:
                        time.sleep(pause)
                xdot = command(scene, i * dt)
                c0 = time.thread_time()
                q_next, res, _ = advance(q, xdot)
                self.cpu[i] = time.thread_time() - c0
                for f in STEP_FIELDS:
                    self.times[f][i] = getattr(res.timings, f)
                self.status[str(res.status)] = self.status.get(str(res.status), 0) + 1
                self.gammas[i] = res.gamma
                self.Q[i] = q
                q = q_next
                self.done = i + 1
        self.q = q

    def result(self) -> dict[str, Any]:
        k = self.done
        gammas = self.gammas[:k]
        return {
            "step": {f: stats_us(self.times[f][:k]) for f in STEP_FIELDS},
            "cpu": stats_us(self.cpu[:k]),
            "status": self.status,
            "gamma_min": float(gammas.min()) if gammas.size else float("nan"),
            "gamma_max": float(gammas.max()) if gammas.size else float("nan"),
            "Q": self.Q[:k],
            "host": self.host[:k],
        }
