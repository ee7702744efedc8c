"""Motion of an obstacle over time: its pose and twist at time ``t``.

An obstacle may carry a *motion*, any callable ``t [s] -> ObstacleState``; the modulated DS then
updates the obstacle to time ``t`` before evaluating (``ModulatedDS.evaluate(X, t)``). Without a
motion the obstacle keeps the state last given with :meth:`Obstacle.set_state` (what a
controller fed by a perception system does each control period).

Rigid-body velocity field of the obstacle at a point ``x`` [m]:

    ẋ_o(x) = v + Ω (x − c),        Ω = −Ωᵀ  (d × d),

with ``c`` the centre, ``v`` its linear velocity [m/s] and ``Ω`` the angular velocity as a
skew-symmetric matrix [rad/s] (in 2-D ``Ω = ω [[0, −1], [1, 0]]``; in 3-D ``Ω x = ω × x``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from multiarm_sca.runtime.modulation.errors import DimensionError, ObstacleSpecError


@dataclass(frozen=True)
class ObstacleState:
    """Pose and twist of an obstacle at one instant.

    Attributes:
        position: centre ``c`` (d,) [m].
        velocity: linear velocity ``v`` (d,) [m/s]; None means at rest.
        orientation: rotation matrix (d, d) (or an angle [rad] in 2-D); None keeps the current.
        angular_velocity: ``ω`` [rad/s] as a scalar (2-D), a 3-vector (3-D) or a skew (d, d)
            matrix; None means not rotating.
    """

    position: np.ndarray
    velocity: np.ndarray | None = None
    orientation: np.ndarray | float | None = None
    angular_velocity: np.ndarray | float | None = None


#: a motion law: time [s] -> state
Motion = Callable[[float], ObstacleState]


def rotation_matrix(orientation: np.ndarray | float | None, dim: int) -> np.ndarray:
    """Rotation matrix (dim, dim) from an angle [rad] (2-D only), a matrix, or None (identity).

    Raises:
        ObstacleSpecError: not a proper rotation (``RᵀR = I``, ``det R = 1``, tolerance 1e-6).
    """
    if orientation is None:
        return np.eye(dim)
    o = np.asarray(orientation, dtype=float)
    if o.ndim == 0:
        if dim != 2:
            raise ObstacleSpecError("orientation", orientation, "an angle is only valid in 2-D")
        c, s = np.cos(float(o)), np.sin(float(o))
        return np.array([[c, -s], [s, c]])
    if o.shape != (dim, dim):
        raise DimensionError("orientation", f"({dim}, {dim})", o.shape)
    if not np.allclose(o.T @ o, np.eye(dim), atol=1e-6) or np.linalg.det(o) < 0:
        raise ObstacleSpecError("orientation", o.tolist(), "not a rotation matrix")
    return o.copy()


def skew_matrix(angular_velocity: np.ndarray | float | None, dim: int) -> np.ndarray:
    """Skew-symmetric angular-velocity matrix Ω (dim, dim) [rad/s] from ω (see module doc)."""
    if angular_velocity is None:
        return np.zeros((dim, dim))
    w = np.asarray(angular_velocity, dtype=float)
    if w.ndim == 0 and dim == 2:
        return float(w) * np.array([[0.0, -1.0], [1.0, 0.0]])
    if w.shape == (3,) and dim == 3:
        return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if w.shape == (dim, dim) and np.allclose(w, -w.T, atol=1e-9):
        return w.copy()
    raise ObstacleSpecError(
        "angular_velocity",
        np.asarray(w).tolist(),
        f"need a scalar (2-D), a 3-vector (3-D) or a skew ({dim}, {dim}) matrix",
    )


def _exp_skew(omega: np.ndarray) -> np.ndarray:
    """Matrix exponential of a skew matrix (Rodrigues in 2-D/3-D, Taylor series otherwise)."""
    dim = omega.shape[0]
    if dim in (2, 3):
        w = (
            np.array([omega[1, 0]])
            if dim == 2
            else np.array([omega[2, 1], omega[0, 2], omega[1, 0]])
        )
        theta = float(np.linalg.norm(w))
        if theta < 1e-12:
            return np.eye(dim)
        k = omega / theta
        return np.eye(dim) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)
    out, term = np.eye(dim), np.eye(dim)
    for i in range(1, 30):
        term = term @ omega / i
        out = out + term
    return out


class ConstantTwist:
    """Motion with a constant linear and angular velocity from an initial pose at ``t0``:

        c(t) = c₀ + v (t − t₀),        R(t) = exp(Ω (t − t₀)) R₀.

    Args:
        position: c₀ (d,) [m].
        velocity: v (d,) [m/s].
        orientation: R₀ (angle in 2-D, or a (d, d) rotation); default identity.
        angular_velocity: ω (see :func:`skew_matrix`) [rad/s]; default 0.
        t0: start time [s].
    """

    def __init__(
        self, position, velocity=None, orientation=None, angular_velocity=None, t0: float = 0.0
    ):
        self.position = np.asarray(position, dtype=float).ravel()
        dim = self.position.shape[0]
        self.velocity = (
            np.zeros(dim) if velocity is None else np.asarray(velocity, dtype=float).ravel()
        )
        if self.velocity.shape != (dim,):
            raise DimensionError("velocity", dim, self.velocity.shape)
        self.orientation = rotation_matrix(orientation, dim)
        self.omega = skew_matrix(angular_velocity, dim)
        self.t0 = float(t0)

    def __call__(self, t: float) -> ObstacleState:
        dt = float(t) - self.t0
        return ObstacleState(
            position=self.position + self.velocity * dt,
            velocity=self.velocity,
            orientation=_exp_skew(self.omega * dt) @ self.orientation,
            angular_velocity=self.omega,
        )
