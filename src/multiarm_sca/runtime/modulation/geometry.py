"""Γ, unit normals and reference directions of all obstacles at a batch of points.

Superellipsoids (spheres, ellipsoids, boxes) are evaluated together, in one pass of numpy
calls over a (K, N, d) stack; other shapes one by one. The per-call cost then hardly grows with
the number of obstacles, which is what keeps a single-point call cheap.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from multiarm_sca.runtime.modulation.obstacle import Obstacle, unit
from multiarm_sca.runtime.modulation.superellipsoid import (
    SuperEllipsoid,
    stacked_gamma_and_gradient,
)


def gammas_and_normals(
    obstacles: Sequence[Obstacle], X: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Γ (K, N) and unit normals n = ∇Γ/‖∇Γ‖ (K, N, d) at X (N, d)."""
    k = len(obstacles)
    supers = [o for o in obstacles if isinstance(o, SuperEllipsoid)]
    if len(supers) == k:
        G, grad = stacked_gamma_and_gradient(supers, X)
        return G, unit(grad)
    G = np.empty((k, X.shape[0]))
    grad = np.empty((k, *X.shape))
    stack = [i for i, o in enumerate(obstacles) if isinstance(o, SuperEllipsoid)]
    if supers:
        G[stack], grad[stack] = stacked_gamma_and_gradient(supers, X)
    for i, o in enumerate(obstacles):
        if not isinstance(o, SuperEllipsoid):
            G[i], grad[i] = o._gamma_and_gradient(X)
    return G, unit(grad)


def reference_directions(obstacles: Sequence[Obstacle], X: np.ndarray) -> np.ndarray:
    """r = (x − x_ref)/‖x − x_ref‖ (K, N, d) at X (N, d)."""
    C = np.array([o.reference_point for o in obstacles])
    return unit(X[None] - C[:, None, :])
