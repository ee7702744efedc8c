"""Fixed-step RK4 integration of a (time-varying) vector field, batched over trajectories.

``field(X, t)``: (N, d), t [s] -> (N, d) (a :class:`.ModulatedDS` is such a field: it moves its
obstacles to t). Returns times (n_steps + 1,) [s] and states (n_steps + 1, N, d).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

TimeField = Callable[[np.ndarray, float], np.ndarray]


def integrate(
    field: TimeField, X0: np.ndarray, dt: float, n_steps: int, t0: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """RK4 with step ``dt`` [s] for ``n_steps`` steps from X0 (N, d) at ``t0``."""
    X = np.array(X0, dtype=float, ndmin=2)
    out = np.empty((n_steps + 1, *X.shape))
    out[0] = X
    t = float(t0)
    for s in range(n_steps):
        k1 = field(X, t)
        k2 = field(X + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = field(X + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = field(X + dt * k3, t + dt)
        X = X + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t += dt
        out[s + 1] = X
    return t0 + dt * np.arange(n_steps + 1), out
