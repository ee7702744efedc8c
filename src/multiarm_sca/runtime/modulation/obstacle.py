"""Base class of the obstacles: pose, margin, reactivity, boundary flag, motion; Γ and normal.

Every obstacle is star-shaped around its reference point (its centre ``c``). In the obstacle
frame, with the safety margin ``η`` (scalar or one per axis) scaling the relative state,

    y = Rᵀ (x − c) / η                    (ordinary obstacle)
    y = Rᵀ (x − c) · η                    (boundary obstacle: the margin shrinks the region)

a concrete shape gives a *radial* distance function ``Γ₀(y) = ‖y‖ / R(y/‖y‖)`` (positively
homogeneous of degree 1: ``Γ₀ = 1`` on the surface, ``< 1`` inside, ``> 1`` outside) and its
gradient. Then

    Γ(x) = Γ₀(y)           (ordinary: the robot lives outside)
    Γ(x) = 1 / Γ₀(y)       (boundary, "inverted": the robot lives inside the surface)

so that in both cases Γ = 1 on the surface, Γ > 1 in the free space and Γ → ∞ far from the
surface (ordinary) or at the reference point (boundary). The normal is ``n = ∇Γ / ‖∇Γ‖``,
pointing into the free space, and the reference direction ``r = (x − c)/‖x − c‖``.

Parameters the modulation reads from each obstacle: the reactivity ``ρ > 0`` (eigenvalues
``1 ∓ w/Γ^{1/ρ}``: larger ρ, earlier reaction) and the repulsion ``c ≥ 1`` (``λ₁ = 1 − c w/Γ^{1/ρ}``
for velocities towards the obstacle: ``c > 1`` pushes away near the surface).
"""

from __future__ import annotations

from operator import mul, sub

import numpy as np

from multiarm_sca.runtime.modulation.errors import DimensionError, ObstacleSpecError
from multiarm_sca.runtime.modulation.motion import (
    Motion,
    ObstacleState,
    rotation_matrix,
    skew_matrix,
)

#: smallest Γ₀ used in divisions (a point at the reference point itself)
_TINY = 1e-12


def as_points(X: np.ndarray, dim: int) -> np.ndarray:
    """``X`` as a float (N, dim) array (a single point (dim,) becomes (1, dim))."""
    A = np.asarray(X, dtype=float)
    if A.ndim == 1:
        A = A[None, :]
    if A.ndim != 2 or A.shape[1] != dim:
        raise DimensionError("points", dim, np.shape(X))
    return A


def unit(V: np.ndarray) -> np.ndarray:
    """Rows of V (..., d) scaled to unit length (a zero row stays zero)."""
    return V / np.maximum(np.sqrt(np.einsum("...i,...i->...", V, V)), _TINY)[..., None]


def invert_gamma(g0: np.ndarray, grad0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Γ and ∇Γ of a boundary from Γ₀ (...) and ∇Γ₀ (..., d): ``1/Γ₀`` and ``−∇Γ₀/Γ₀²``."""
    gb = 1.0 / np.maximum(g0, _TINY)
    return gb, grad0 * (-(gb * gb))[..., None]


def _positive(name: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ObstacleSpecError(name, np.asarray(value).tolist(), "must be finite and > 0")
    return v


class Obstacle:
    """An obstacle (or a boundary) in R^d, d ≥ 2. Subclasses implement :meth:`_radial`.

    Args:
        center: reference point ``c`` (d,) [m]; the shape is star-shaped around it.
        orientation: rotation of the obstacle frame (angle [rad] in 2-D or a (d, d) matrix).
        margin: safety margin ``η > 0`` (scalar or (d,) in the obstacle frame), scaling of the
            relative state; η > 1 enlarges an obstacle, shrinks a boundary.
        reactivity: ``ρ > 0``.
        repulsion: ``c ≥ 1`` (1 is the original modulation).
        boundary: True for an inverted obstacle enclosing the robot.
        velocity, angular_velocity: current twist (see :mod:`.motion`).
        motion: optional callable ``t -> ObstacleState`` used by :meth:`at_time` (the
            obstacle starts in the state ``motion(0)``).
    """

    dim: int

    def __init__(
        self,
        center,
        *,
        orientation=None,
        margin=1.0,
        reactivity: float = 1.0,
        repulsion: float = 1.0,
        boundary: bool = False,
        velocity=None,
        angular_velocity=None,
        motion: Motion | None = None,
    ):
        c = np.asarray(center, dtype=float).ravel()
        if c.shape[0] < 2:
            raise DimensionError("center", ">= 2", c.shape)
        self.dim = int(c.shape[0])
        m = _positive("margin", margin)
        if m.shape not in ((), (self.dim,)):
            raise DimensionError("margin", self.dim, m.shape)
        self.margin = m
        self.reactivity = float(_positive("reactivity", reactivity))
        if not np.isfinite(repulsion) or repulsion < 1.0:
            raise ObstacleSpecError("repulsion", repulsion, "must be >= 1")
        self.repulsion = float(repulsion)
        self.boundary = bool(boundary)
        self._scale = np.broadcast_to(m if self.boundary else 1.0 / m, (self.dim,)).copy()
        self._s_list = self._scale.tolist()
        self.motion = motion
        self.orientation = np.eye(self.dim)  # set_state sets the rest (and a given orientation)
        self.set_state(ObstacleState(c, velocity, orientation, angular_velocity))
        self.at_time(0.0)  # with a motion, start from its state at t = 0

    # ------------------------------------------------------------------ state
    def set_state(self, state: ObstacleState) -> None:
        """Set centre [m], velocity [m/s], orientation and angular velocity [rad/s]."""
        c = np.asarray(state.position, dtype=float).ravel()
        if c.shape != (self.dim,):
            raise DimensionError("position", self.dim, c.shape)
        self.center = c
        if state.orientation is not None:
            self.orientation = rotation_matrix(state.orientation, self.dim)
        v = np.zeros(self.dim) if state.velocity is None else np.asarray(state.velocity, float)
        if v.shape != (self.dim,):
            raise DimensionError("velocity", self.dim, v.shape)
        self.linear_velocity = v.ravel().copy()
        self.omega = skew_matrix(state.angular_velocity, self.dim)
        self._moving = bool(np.any(self.linear_velocity) or np.any(self.omega))
        # Python-float copies for the single-point path
        self._c_list = self.center.tolist()
        self._r_list = self.orientation.tolist()
        self._rt_list = self.orientation.T.tolist()
        self._v_list = self.linear_velocity.tolist()
        self._w_list = self.omega.tolist()

    def at_time(self, t: float) -> None:
        """Move the obstacle to time ``t`` [s] with its motion (no-op without one)."""
        if self.motion is not None:
            self.set_state(self.motion(float(t)))

    @property
    def reference_point(self) -> np.ndarray:
        """Reference point ``x_ref`` (d,) [m] (the centre)."""
        return self.center

    @property
    def is_moving(self) -> bool:
        """True when the current linear or angular velocity is not zero."""
        return self._moving

    # ------------------------------------------------------------------ shape
    def _radial(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Γ₀(y) (N,) and ∇_y Γ₀ (N, d) in the scaled obstacle frame."""
        raise NotImplementedError

    def gamma_and_gradient(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Γ(x) (N,) and ∇Γ(x) (N, d) [1/m] in the world frame, for X (N, d)."""
        return self._gamma_and_gradient(as_points(X, self.dim))

    def _gamma_and_gradient(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Y = ((X - self.center) @ self.orientation) * self._scale
        g0, grad0 = self._radial(Y)
        grad = (grad0 * self._scale) @ self.orientation.T
        return invert_gamma(g0, grad) if self.boundary else (g0, grad)

    def _radial_point(self, y: list[float]) -> tuple[float, list[float]]:
        """:meth:`_radial` for one point on Python floats (subclasses may do it without numpy)."""
        g, grad = self._radial(np.array([y]))
        return float(g[0]), grad[0].tolist()

    def _point_gamma_and_gradient(self, x: list[float]) -> tuple[float, list[float]]:
        """Γ and ∇Γ at one point, on Python floats (same values as :meth:`gamma_and_gradient`)."""
        d = list(map(sub, x, self._c_list))
        y = [s * sum(map(mul, col, d)) for s, col in zip(self._s_list, self._rt_list, strict=True)]
        g, gy = self._radial_point(y)
        gs = list(map(mul, gy, self._s_list))
        grad = [sum(map(mul, row, gs)) for row in self._r_list]
        if self.boundary:
            g = max(g, _TINY)
            k = -1.0 / (g * g)
            return 1.0 / g, [k * a for a in grad]
        return g, grad

    def _point_velocity(self, x: list[float]) -> list[float]:
        """:meth:`point_velocity` at one point, on Python floats."""
        d = list(map(sub, x, self._c_list))
        return [
            v + sum(map(mul, row, d)) for v, row in zip(self._v_list, self._w_list, strict=True)
        ]

    def gamma(self, X: np.ndarray) -> np.ndarray:
        """Γ(x) (N,): 1 on the surface, > 1 in the free space."""
        return self.gamma_and_gradient(X)[0]

    def normal(self, X: np.ndarray) -> np.ndarray:
        """Unit normal ``∇Γ/‖∇Γ‖`` (N, d), pointing into the free space."""
        return unit(self.gamma_and_gradient(X)[1])

    def reference_direction(self, X: np.ndarray) -> np.ndarray:
        """``r = (x − x_ref)/‖x − x_ref‖`` (N, d)."""
        return unit(as_points(X, self.dim) - self.center)

    def surface_point(self, X: np.ndarray) -> np.ndarray:
        """The surface point on the ray from the reference point through each x (N, d) [m].

        Γ₀ is homogeneous of degree 1 in ``x − c``, so it is ``c + (x − c)/Γ₀(x)``."""
        X = as_points(X, self.dim)
        g = self.gamma(X)
        g0 = 1.0 / g if self.boundary else g
        return self.center + (X - self.center) / np.maximum(g0, _TINY)[:, None]

    def point_velocity(self, X: np.ndarray) -> np.ndarray:
        """Velocity of the obstacle's rigid-body motion at X, ``v + Ω (x − c)`` (N, d) [m/s]."""
        X = as_points(X, self.dim)
        return self.linear_velocity + (X - self.center) @ self.omega.T
