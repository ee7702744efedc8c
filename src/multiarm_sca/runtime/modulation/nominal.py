"""Nominal dynamical systems ``ẋ = f(x)``, batched: (N, d) -> (N, d).

* :class:`LinearDS`: ``f(x) = −A (x − x*)``, optionally capped at ``v_max`` [m/s]
  (``f ← f · min(1, v_max/‖f‖)``). ``x*`` may be (d,) or (N, d) (one attractor per row, e.g.
  one per arm), A a scalar gain [1/s] or a (d, d) matrix with positive-definite symmetric part.
* :class:`LimitCycleDS`: the limit cycle of Khansari & Billard (2012), a Van der Pol
  oscillator ``ẋ₁ = x₂, ẋ₂ = −x₁ + μ x₂ (1 − x₁²)`` (μ = 0.9), 2-D.
"""

from __future__ import annotations

import numpy as np

from multiarm_sca.runtime.modulation.errors import DimensionError, ObstacleSpecError


class LinearDS:
    """``f(x) = −A (x − x*)`` with optional speed cap (see module doc)."""

    def __init__(self, attractor, gain=1.0, max_speed: float | None = None):
        self.attractor = np.asarray(attractor, dtype=float)
        A = np.asarray(gain, dtype=float)
        if A.ndim not in (0, 2):
            raise ObstacleSpecError("gain", A.tolist(), "scalar or (d, d) matrix")
        if A.ndim == 2 and np.any(np.linalg.eigvalsh(A + A.T) <= 0):
            raise ObstacleSpecError("gain", A.tolist(), "symmetric part must be positive definite")
        if A.ndim == 0 and float(A) <= 0:
            raise ObstacleSpecError("gain", float(A), "must be > 0")
        self.gain = A
        if max_speed is not None and not max_speed > 0:
            raise ObstacleSpecError("max_speed", max_speed, "must be > 0")
        self.max_speed = max_speed

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape[-1] != self.attractor.shape[-1]:
            raise DimensionError("points", self.attractor.shape[-1], X.shape)
        E = X - self.attractor
        F = -self.gain * E if self.gain.ndim == 0 else -E @ self.gain.T
        if self.max_speed is not None:
            s = np.linalg.norm(F, axis=-1, keepdims=True)
            F = F * np.minimum(1.0, self.max_speed / np.maximum(s, 1e-300))
        return F


class LimitCycleDS:
    """``ẋ₁ = x₂, ẋ₂ = −x₁ + μ x₂ (1 − x₁²)`` (2-D), μ = 0.9 by default."""

    def __init__(self, mu: float = 0.9):
        self.mu = float(mu)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.shape[-1] != 2:
            raise DimensionError("points", 2, X.shape)
        x1, x2 = X[..., 0], X[..., 1]
        return np.stack([x2, -x1 + self.mu * x2 * (1.0 - x1 * x1)], axis=-1)
