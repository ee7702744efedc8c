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


#: relaxation levels of :class:`MotionLimits` (``StepResult.limits_relaxed``)
RELAXED = ("", "jerk", "acceleration")


class MotionLimits:
    """The joint-velocity box of one command under velocity, position, acceleration and jerk
    limits, from the previous command.

    For joint j (velocity limit v, acceleration limit a, jerk limit J, period dt, previous
    command q̇ₚ and acceleration aₚ = (q̇ₚ − q̇ₚₚ)/dt, distance s to a position limit)::

        B  = the box of :class:`VelocityBounds`, with the speed towards a limit also
             ≤ f(s) = −a'τ + √((a'τ)² + 2a'·s),   a' = a/2,  τ = dt + a/J
        A  = [q̇ₚ − a·dt, q̇ₚ + a·dt]                                (|q̈| ≤ a)
        Jk = q̇ₚ + dt·[aₚ − J·dt, aₚ + J·dt]                         (|Δq̈|/dt ≤ J)

    f(s) is the speed from which a joint that first keeps going for τ (the jerk ramp and one
    period) and then brakes at a/2 stops within s: following it takes the deceleration a/2
    (plus O(dt)), within A, so a command in B ∩ A has a successor in the next B ∩ A (the
    position and velocity box is never left for lack of deceleration). The box is B ∩ A ∩ Jk;
    a joint whose intersection is empty relaxes jerk first (B ∩ A), then acceleration (the
    point of B nearest A). ``stage`` 1 and 2 relax every joint (jerk, then acceleration:
    B alone), for a QP that is infeasible with the tighter box.

    Args:
        bounds: the velocity and position box.
        acceleration, jerk: (n,) limits [rad/s², rad/s³] (> 0).
        dt: control period [s].
    """

    def __init__(
        self, bounds: VelocityBounds, acceleration: np.ndarray, jerk: np.ndarray, dt: float
    ):
        a = np.asarray(acceleration, dtype=float)
        j = np.asarray(jerk, dtype=float)
        n = len(bounds.velocity_limit)
        if a.shape != (n,) or j.shape != (n,):
            raise ValueError(f"acceleration and jerk limits need {n} entries")
        if not (
            np.all(np.isfinite(a)) and np.all(a > 0) and np.all(np.isfinite(j)) and np.all(j > 0)
        ):
            raise ValueError("acceleration and jerk limits must be finite and > 0")
        self.bounds = bounds
        self.acceleration = a
        self.jerk = j
        self.dt = float(dt)
        self.step_acc = a * dt  # [rad/s] per period
        self.step_jerk = j * dt * dt
        self.tau = dt + a / j
        self._a2 = 0.5 * a
        self._a2tau = self._a2 * self.tau
        self._b_lo = np.empty(n)
        self._b_hi = np.empty(n)

    def braking_speed(self, s: np.ndarray) -> np.ndarray:
        """f(s) [rad/s] of the class docstring, for distances s ≥ 0 [rad] to a limit."""
        c = self._a2tau
        return np.sqrt(c * c + 2.0 * self._a2 * np.maximum(s, 0.0)) - c

    def position_box(self, q: np.ndarray, lo_out: np.ndarray, hi_out: np.ndarray) -> None:
        """B at q (the velocity box with room to brake before the position limits)."""
        b = self.bounds
        b(q, lo_out, hi_out)
        np.minimum(hi_out, self.braking_speed(b.upper - q), out=hi_out)
        np.maximum(lo_out, -self.braking_speed(q - b.lower), out=lo_out)

    def __call__(
        self,
        q: np.ndarray,
        qdot_prev: np.ndarray,
        acc_prev: np.ndarray,
        lo_out: np.ndarray,
        hi_out: np.ndarray,
        stage: int = 0,
    ) -> int:
        """Write the box at q into ``lo_out``/``hi_out``; returns the relaxation level used
        (0 none, 1 jerk, 2 acceleration; at least ``stage``)."""
        blo, bhi = self._b_lo, self._b_hi
        self.position_box(q, blo, bhi)
        if stage >= 2:
            lo_out[:] = blo
            hi_out[:] = bhi
            return 2
        alo = np.maximum(blo, qdot_prev - self.step_acc)
        ahi = np.minimum(bhi, qdot_prev + self.step_acc)
        level = stage
        if stage == 0:
            base = qdot_prev + self.dt * acc_prev
            lo = np.maximum(alo, base - self.step_jerk)
            hi = np.minimum(ahi, base + self.step_jerk)
            bad = lo > hi
            if bad.any():
                level = 1
                lo[bad], hi[bad] = alo[bad], ahi[bad]
        else:
            lo, hi = alo, ahi
        bad = lo > hi
        if bad.any():
            level = 2
            near = np.clip(qdot_prev, blo, bhi)  # the point of B nearest A
            lo[bad] = hi[bad] = near[bad]
        lo_out[:] = lo
        hi_out[:] = hi
        return level

    def broken(self, qdot: np.ndarray, qdot_prev: np.ndarray, acc_prev: np.ndarray) -> str:
        """Which limit the command ``qdot`` after ``qdot_prev`` (whose acceleration was
        ``acc_prev``) breaks: ``""`` none, ``"jerk"``, or ``"acceleration"`` (to 1e-9 of
        the limits' per-period steps, round-off of the box)."""
        dv = qdot - qdot_prev
        if np.any(np.abs(dv) > self.step_acc * (1 + 1e-9) + 1e-12):
            return RELAXED[2]
        if np.any(np.abs(dv - self.dt * acc_prev) > self.step_jerk * (1 + 1e-9) + 1e-12):
            return RELAXED[1]
        return RELAXED[0]
