"""Nominal task-space dynamical systems: per arm, a linear DS towards a (possibly moving)
target with a speed cap; the result is the ``xdot_des`` the controller takes.

For arm ``a`` with task-frame position ``x_a`` [m] (world frame) and target ``x*_a(t)``:

    ẋ_a = sat_v( −A_a (x_a − x*_a(t)) ),      sat_v(u) = u · min(1, v_max / ‖u‖)

with a symmetric positive definite gain ``A_a`` [1/s] and the speed cap ``v_max`` [m/s]. With a
constant target, ``V = ½‖x − x*‖²`` decreases along the flow (``V̇ = −eᵀ A e · s ≤ 0``, ``s > 0``
the saturation factor), so the target is the unique, globally asymptotically stable attractor.
With a moving target the DS chases it; no feed-forward of ``ẋ*`` is added unless asked
(``feedforward=True`` adds ``ẋ*(t)`` before the cap, which removes the steady tracking lag of a
target moving at constant speed below the cap).

Optionally, each arm's DS is modulated around external obstacles of the scene
(:mod:`multiarm_sca.runtime.modulation`, ``ẋ = M(x) f(x)``); the speed cap is applied after
the modulation (a positive scaling keeps the direction, hence the impenetrability guarantee).

Only numpy here (runtime layer).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from multiarm_sca.scene.errors import MultiarmScaError


class DSError(MultiarmScaError, ValueError):
    """A nominal DS or target trajectory was given an invalid setting or input."""


#: position function of time: t [s] -> x* (3,) [m]
TargetFunction = Callable[[float], np.ndarray]


@dataclass(frozen=True)
class TargetTrajectory:
    """A target position over time, ``x*(t)`` [m]: constant, sampled, or a function of time.

    Build with :meth:`constant`, :meth:`from_samples` or :meth:`from_function`. Sampled targets
    are interpolated linearly between samples and held constant before the first and after the
    last sample.
    """

    times: np.ndarray  # (K,) [s], strictly increasing (K = 1: constant target)
    points: np.ndarray  # (K, d) [m]
    function: TargetFunction | None = None
    dt_velocity: float = 1e-3  # [s] step of the central difference used for ẋ* of a function

    @classmethod
    def constant(cls, x: np.ndarray | Sequence[float]) -> TargetTrajectory:
        p = np.asarray(x, dtype=float).reshape(1, -1)
        _check_finite(p, "target")
        return cls(times=np.zeros(1), points=p)

    @classmethod
    def from_samples(cls, times: Sequence[float] | np.ndarray, points) -> TargetTrajectory:
        t = np.asarray(times, dtype=float).ravel()
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[0] != t.shape[0] or t.shape[0] == 0:
            raise DSError(f"target samples: times {t.shape} and points {p.shape} do not match")
        _check_finite(p, "target samples")
        if t.shape[0] > 1 and np.any(np.diff(t) <= 0):
            raise DSError("target sample times must be strictly increasing")
        return cls(times=t, points=p)

    @classmethod
    def from_function(cls, f: TargetFunction, dim: int = 3) -> TargetTrajectory:
        p0 = np.asarray(f(0.0), dtype=float).ravel()
        if p0.shape != (dim,):
            raise DSError(f"target function returns shape {p0.shape}; expected ({dim},)")
        return cls(times=np.zeros(1), points=p0[None], function=f)

    @property
    def dim(self) -> int:
        return int(self.points.shape[1])

    @property
    def is_moving(self) -> bool:
        return self.function is not None or self.times.shape[0] > 1

    def position(self, t: float) -> np.ndarray:
        """x*(t) [m]."""
        if self.function is not None:
            return np.asarray(self.function(float(t)), dtype=float).ravel()
        ts, ps = self.times, self.points
        if ts.shape[0] == 1 or t <= ts[0]:
            return ps[0].copy()
        if t >= ts[-1]:
            return ps[-1].copy()
        k = int(np.searchsorted(ts, t, side="right")) - 1
        w = (t - ts[k]) / (ts[k + 1] - ts[k])
        return (1.0 - w) * ps[k] + w * ps[k + 1]

    def velocity(self, t: float) -> np.ndarray:
        """ẋ*(t) [m/s]: slope of the active segment (samples) or a central difference."""
        if self.function is not None:
            h = self.dt_velocity
            return (self.position(t + h) - self.position(t - h)) / (2.0 * h)
        ts, ps = self.times, self.points
        if ts.shape[0] == 1 or t < ts[0] or t >= ts[-1]:
            return np.zeros(self.dim)
        k = int(np.searchsorted(ts, t, side="right")) - 1
        return (ps[k + 1] - ps[k]) / (ts[k + 1] - ts[k])


def _check_finite(a: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(a)):
        raise DSError(f"{what} is not finite")


def cap_speed(v: np.ndarray, v_max: float) -> np.ndarray:
    """Scale each row of ``v`` (N, d) [m/s] down to norm ``≤ v_max``, keeping its direction."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    scale = np.minimum(1.0, v_max / np.maximum(norm, 1e-300))
    return v * scale


@dataclass
class LinearDS:
    """ẋ = sat_v(−A (x − x*(t)) [+ ẋ*(t)]) for one task point.

    Attributes:
        target: the target trajectory x*(t) [m].
        gain: A [1/s], a scalar or a (d, d) symmetric positive definite matrix.
        max_speed: v_max [m/s] (``inf``: no cap).
        feedforward: add the target velocity ẋ*(t) before the cap.
    """

    target: TargetTrajectory
    gain: float | np.ndarray = 2.0
    max_speed: float = 0.25
    feedforward: bool = False
    _A: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        d = self.target.dim
        A = np.asarray(self.gain, dtype=float)
        A = A * np.eye(d) if A.ndim == 0 else A
        if A.shape != (d, d) or not np.all(np.isfinite(A)):
            raise DSError(f"gain must be a scalar or a ({d}, {d}) matrix; got shape {A.shape}")
        if not np.allclose(A, A.T) or np.linalg.eigvalsh(0.5 * (A + A.T)).min() <= 0:
            raise DSError("gain A must be symmetric positive definite (the target must attract)")
        if not self.max_speed > 0:
            raise DSError(f"max_speed must be > 0 m/s; got {self.max_speed}")
        self._A = A

    def unbounded(self, x: np.ndarray, t: float) -> np.ndarray:
        """−A (x − x*(t)) [+ ẋ*(t)] for points x (N, d) or (d,), before the speed cap."""
        v = -(np.asarray(x, dtype=float) - self.target.position(t)) @ self._A.T
        if self.feedforward and self.target.is_moving:
            v = v + self.target.velocity(t)
        return v

    def __call__(self, x: np.ndarray, t: float = 0.0) -> np.ndarray:
        """ẋ [m/s] at points x (N, d) or (d,) and time t [s]."""
        return cap_speed(self.unbounded(x, t), self.max_speed)


class TaskSpaceDS:
    """The nominal DS of every arm of a scene, optionally modulated around external obstacles.

    Args:
        systems: one :class:`LinearDS` per arm, in scene order.
        obstacles: external obstacles (``multiarm_sca.runtime.modulation`` obstacles); when
            given, each arm's velocity is ``M(x) f(x)`` (moving obstacles included through the
            modulation's own relative-velocity handling).
        modulation_options: keyword arguments for the modulated DS (e.g. the basis).
    """

    def __init__(
        self,
        systems: Sequence[LinearDS],
        obstacles: Sequence | None = None,
        modulation_options: dict | None = None,
    ):
        if not systems:
            raise DSError("TaskSpaceDS needs one DS per arm")
        self.systems = list(systems)
        self.obstacles = list(obstacles or [])
        self._t = 0.0
        self._modulated = []
        if self.obstacles:
            from multiarm_sca.runtime.modulation import ModulatedDS

            for a, _ in enumerate(self.systems):
                self._modulated.append(
                    ModulatedDS(self._nominal_of(a), self.obstacles, **(modulation_options or {}))
                )

    @property
    def n_arms(self) -> int:
        return len(self.systems)

    def _nominal_of(self, a: int) -> Callable[[np.ndarray], np.ndarray]:
        # The modulation calls f(X) with X (N, d); time is taken from the current evaluation.
        return lambda X: self.systems[a].unbounded(X, self._t)

    def targets(self, t: float) -> np.ndarray:
        """x*(t) of every arm, (n_arms, d) [m]."""
        return np.stack([s.target.position(t) for s in self.systems])

    def __call__(self, X: np.ndarray, t: float = 0.0) -> np.ndarray:
        """xdot_des (n_arms, d) [m/s] for the task positions X (n_arms, d) at time t [s]."""
        X = np.asarray(X, dtype=float)
        if X.shape[0] != self.n_arms:
            raise DSError(f"X has {X.shape[0]} rows; the DS has {self.n_arms} arms")
        out = np.empty_like(X)
        if not self._modulated:
            for a, s in enumerate(self.systems):
                out[a] = s(X[a], t)
            return out
        self._t = float(t)
        for a, (s, m) in enumerate(zip(self.systems, self._modulated, strict=True)):
            out[a] = cap_speed(np.asarray(m.evaluate(X[a : a + 1], t))[0], s.max_speed)
        return out
