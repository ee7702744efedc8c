"""Shared obstacles and checks for the DS-modulation tests."""

from __future__ import annotations

import numpy as np

from multiarm_sca.runtime.modulation import Cuboid, Ellipsoid, Obstacle, Sphere, StarShaped

STAR_AMPLITUDE = 0.35
STAR_LOBES = 5


def star_radius(th):
    return 1.0 + STAR_AMPLITUDE * np.cos(STAR_LOBES * th)


def star_dradius(th):
    return -STAR_AMPLITUDE * STAR_LOBES * np.sin(STAR_LOBES * th)


def star2d(center=(0.0, 0.0), **kwargs) -> StarShaped:
    """Concave 5-lobed star, R(θ) = 1 + 0.35 cos 5θ (analytic gradient)."""
    return StarShaped.polar(center, star_radius, star_dradius, **kwargs)


def star3d(center=(0.0, 0.0, 0.0), **kwargs) -> StarShaped:
    """3-D star-shaped blob, R(u) = 1 + 0.3 u_x u_y + 0.2 u_z² (finite-difference gradient)."""

    def radius(U):
        return 1.0 + 0.3 * U[:, 0] * U[:, 1] + 0.2 * U[:, 2] ** 2

    return StarShaped(center, radius, **kwargs)


def all_shapes(dim: int, boundary: bool = False) -> list[Obstacle]:
    """One obstacle of each kind in dimension ``dim``, rotated, with margins."""
    rng = np.random.default_rng(7)
    q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    c = rng.normal(size=dim)
    kw = {"boundary": boundary}
    shapes: list[Obstacle] = [
        Sphere(c, 0.8, margin=1.2, **kw),
        Ellipsoid(c, np.linspace(0.5, 1.5, dim), orientation=q, **kw),
        Cuboid(c, np.linspace(0.6, 1.0, dim), orientation=q, margin=np.linspace(1, 1.3, dim), **kw),
    ]
    if dim == 2:
        shapes.append(star2d(c, orientation=0.3, **kw))
    if dim == 3:
        shapes.append(star3d(c, orientation=q, **kw))
    return shapes


def point_min_gamma(obstacles, X) -> np.ndarray:
    """Smallest Γ over the obstacles at each point of X (N, d) -> (N,)."""
    return np.stack([o.gamma(X) for o in obstacles]).min(axis=0)


def min_gamma(obstacles, X) -> float:
    """Smallest Γ over obstacles and points X (..., d)."""
    return float(point_min_gamma(obstacles, X.reshape(-1, X.shape[-1])).min())
