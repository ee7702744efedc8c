"""Superellipsoids: sphere, ellipsoid and the smooth cuboid of Khansari & Billard (2012).

In the scaled obstacle frame ``y`` (see :mod:`.obstacle`), with half-axes ``a`` (d,) [m] and
power ``p ≥ 1``, the original uses ``Σᵢ (yᵢ/aᵢ)^{2p}``; we use its degree-1 homogeneous root

    Γ₀(y) = ( Σᵢ |yᵢ/aᵢ|^{2p} )^{1/(2p)},     ∂Γ₀/∂yᵢ = sign(yᵢ) (zᵢ/Γ₀)^{2p−1} / aᵢ,  zᵢ = |yᵢ|/aᵢ

(same surface and normals; Γ grows linearly with the distance, the reactivity ρ sets how fast
the modulation fades: the original's Γ^{2p} corresponds to ρ/(2p)). p = 1 is an ellipsoid;
a large p (default 4 for :class:`Cuboid`) a box with rounded edges. Computed as
``m · (Σ (zᵢ/m)^{2p})^{1/(2p)}``, ``m = maxᵢ zᵢ``, so large p does not overflow.
"""

from __future__ import annotations

import math
from operator import mul

import numpy as np

from multiarm_sca.runtime.modulation.errors import DimensionError, ObstacleSpecError
from multiarm_sca.runtime.modulation.obstacle import _TINY, Obstacle, invert_gamma


class SuperEllipsoid(Obstacle):
    """Superellipsoid with half-axes ``axes`` (d,) [m] and power ``power ≥ 1``.

    Other keyword arguments: see :class:`~.obstacle.Obstacle`.
    """

    def __init__(self, center, axes, power: float = 1.0, **kwargs):
        super().__init__(center, **kwargs)
        a = np.broadcast_to(np.asarray(axes, dtype=float), (self.dim,)).copy()
        if np.asarray(axes).ndim > 1 or np.asarray(axes).size not in (1, self.dim):
            raise DimensionError("axes", self.dim, np.shape(axes))
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ObstacleSpecError("axes", a.tolist(), "half-axes must be finite and > 0")
        if not np.isfinite(power) or power < 1.0:
            raise ObstacleSpecError("power", power, "must be >= 1")
        self.axes = a
        self.power = float(power)
        self._inv_axes = 1.0 / a
        self._ia_list = self._inv_axes.tolist()

    def _radial(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.power == 1.0:  # ellipsoid: a plain norm, fewer numpy calls
            Z = Y * self._inv_axes
            g = np.maximum(np.sqrt(np.einsum("ij,ij->i", Z, Z)), _TINY)
            return g, Y * (self._inv_axes * self._inv_axes) / g[:, None]
        return superellipsoid_radial(Y, self._inv_axes, np.asarray(2.0 * self.power))

    def _radial_point(self, y: list[float]) -> tuple[float, list[float]]:
        ia = self._ia_list
        if self.power == 1.0:
            z = list(map(mul, y, ia))
            g = max(math.sqrt(sum(map(mul, z, z))), _TINY)
            return g, [zi * b / g for zi, b in zip(z, ia, strict=True)]
        q = 2.0 * self.power
        z = [abs(a) * b for a, b in zip(y, ia, strict=True)]
        m = max(max(z), _TINY)
        g = max(m * sum((zi / m) ** q for zi in z) ** (1.0 / q), _TINY)
        return g, [
            math.copysign((zi / g) ** (q - 1.0), yi) * b if yi != 0.0 else 0.0
            for zi, yi, b in zip(z, y, ia, strict=True)
        ]


class Ellipsoid(SuperEllipsoid):
    """Ellipsoid with half-axes ``axes`` (d,) [m] and an ``orientation``."""

    def __init__(self, center, axes, **kwargs):
        super().__init__(center, axes, power=1.0, **kwargs)


class Sphere(SuperEllipsoid):
    """Sphere (a circle in 2-D) of radius ``radius`` [m]."""

    def __init__(self, center, radius: float, **kwargs):
        if not np.isfinite(radius) or radius <= 0:
            raise ObstacleSpecError("radius", radius, "must be finite and > 0")
        super().__init__(center, float(radius), power=1.0, **kwargs)
        self.radius = float(radius)


class Cuboid(SuperEllipsoid):
    """Box with half-sizes ``half_sizes`` (d,) [m], edges rounded by the power ``p``."""

    def __init__(self, center, half_sizes, power: float = 4.0, **kwargs):
        super().__init__(center, half_sizes, power=power, **kwargs)


def stacked_gamma_and_gradient(
    obstacles: list[SuperEllipsoid], X: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Γ (K, N) and ∇Γ (K, N, d) of K superellipsoids at X (N, d) in one pass of numpy
    calls (the same values as :meth:`Obstacle.gamma_and_gradient`, obstacle by obstacle)."""
    C = np.array([o.center for o in obstacles])
    R = np.array([o.orientation for o in obstacles])
    S = np.array([o._scale for o in obstacles])[:, None, :]
    A = np.array([o._inv_axes for o in obstacles])[:, None, :]
    q = np.array([2.0 * o.power for o in obstacles])[:, None]
    Y = np.matmul(X[None] - C[:, None, :], R) * S
    g, grad = superellipsoid_radial(Y, A, q)
    grad = np.matmul(grad * S, R.transpose(0, 2, 1))
    boundary = np.array([o.boundary for o in obstacles])
    if np.any(boundary):
        gb, grad_b = invert_gamma(g, grad)
        grad = np.where(boundary[:, None, None], grad_b, grad)
        g = np.where(boundary[:, None], gb, g)
    return g, grad


def superellipsoid_radial(
    Y: np.ndarray, inv_axes: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Γ₀ (..., N) and ∇_y Γ₀ (..., N, d) at Y (..., N, d) (module doc), ``1/a`` broadcast
    against Y and ``q = 2p`` against Γ₀ (one obstacle, or a (K, N, d) stack of them)."""
    Z = np.abs(Y) * inv_axes
    m = np.maximum(Z.max(axis=-1), _TINY)
    g = np.maximum(m * ((Z / m[..., None]) ** q[..., None]).sum(axis=-1) ** (1.0 / q), _TINY)
    grad = np.sign(Y) * (Z / g[..., None]) ** (q[..., None] - 1.0) * inv_axes
    return g, grad
