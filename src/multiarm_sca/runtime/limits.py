"""Joint-velocity bounds from velocity limits and from position limits shaped near them.

For joint j with position limits [lⱼ, uⱼ], velocity limit vⱼ and the current position qⱼ::

    κⱼ       = min(vⱼ / margin, gain / dt)                                   [1/s]
    q̇ⱼ_max   = clip(min(vⱼ,  κⱼ (uⱼ − qⱼ)), 0, vⱼ)
    q̇ⱼ_min   = −clip(min(vⱼ, κⱼ (qⱼ − lⱼ)), 0, vⱼ)

Far from the limits the box is ``[−v, v]``. Within ``margin`` of a limit the speed towards it
is proportional to the distance (approach at most exponential, time constant margin/v), and
``gain/dt`` with ``gain ≤ 1`` guarantees that one step ``q + dt·q̇`` never crosses the limit.
The box always contains 0.
"""

from __future__ import annotations

import numpy as np


class VelocityBounds:
    """Precomputed joint-velocity box shaping (see the module docstring).

    Args:
        lower, upper: (n,) position limits [rad or m].
        velocity_limit: (n,) velocity limits [rad/s or m/s], > 0.
        dt: control period [s].
        margin: distance to a position limit below which the velocity towards it is reduced
            [rad or m].
        gain: fraction (0, 1] of the remaining distance one step may cover.
    """

    def __init__(
        self,
        lower: np.ndarray,
        upper: np.ndarray,
        velocity_limit: np.ndarray,
        dt: float,
        margin: float = 0.1,
        gain: float = 0.5,
    ):
        v = np.asarray(velocity_limit, dtype=float)
        if not (np.all(np.isfinite(v)) and np.all(v > 0)):
            raise ValueError("velocity limits must be finite and > 0")
        if not margin > 0:
            raise ValueError(f"margin must be > 0, got {margin}")
        if not 0 < gain <= 1:
            raise ValueError(f"gain must be in (0, 1], got {gain}")
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.velocity_limit = v
        self.kappa = np.minimum(v / margin, gain / dt)
        n = len(v)
        # rows [lower − q; upper − q], scaled by κ and clipped to [[−v, 0]; [0, v]]
        self._limits = np.vstack([self.lower, self.upper])
        self._clip_lo = np.vstack([-v, np.zeros(n)])
        self._clip_hi = np.vstack([np.zeros(n), v])
        self._t = np.empty((2, n))

    def __call__(self, q: np.ndarray, lo_out: np.ndarray, hi_out: np.ndarray) -> None:
        """Write the box of q̇ at q (validated by the caller, ``scene.limits.check``) into
        ``lo_out`` and ``hi_out`` (n,)."""
        t = self._t
        np.subtract(self._limits, q, out=t)  # distances to the limits, signed
        np.multiply(t, self.kappa, out=t)
        np.maximum(t, self._clip_lo, out=t)
        np.minimum(t, self._clip_hi, out=t)
        lo_out[:] = t[0]
        hi_out[:] = t[1]
