"""Star-shaped obstacle given by a radial function around its reference point.

In the scaled obstacle frame ``y`` (see :mod:`.obstacle`), with ``u = y/‖y‖`` and the radius
``R(u) > 0`` [m] of the surface in direction ``u``:

    Γ₀(y) = ‖y‖ / R(u),        ∇Γ₀ = ( u − g_t / R ) / R,       g_t = (I − u uᵀ) ∇_u R

where ``g_t`` is the tangential gradient of R on the unit sphere. Give it with
``radius_gradient`` or let it be computed by central differences of ``R(normalize(u + h eⱼ))``
(``d/dh`` at 0 is ``[(I − uuᵀ)∇R]ⱼ``; 2d extra batched calls of R). In 2-D,
:meth:`StarShaped.polar` takes ``R(θ)`` and ``R'(θ)`` (``g_t = R'(θ) (−sin θ, cos θ)``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from multiarm_sca.runtime.modulation.errors import ObstacleSpecError
from multiarm_sca.runtime.modulation.obstacle import _TINY, Obstacle

#: radius function: unit directions (N, d) in the obstacle frame -> radii (N,) [m]
RadiusFunction = Callable[[np.ndarray], np.ndarray]


class StarShaped(Obstacle):
    """Obstacle whose surface is ``{c + R(u) u}`` in the obstacle frame (star-shaped around c).

    Args:
        center: reference point (d,) [m].
        radius: ``R(u)``: (N, d) unit vectors -> (N,) radii > 0 [m].
        radius_gradient: optional ``∇_u R``: (N, d) -> (N, d) (only its tangential part is used).
        fd_step: step of the central differences when ``radius_gradient`` is None.
        **kwargs: see :class:`~.obstacle.Obstacle`.
    """

    def __init__(
        self,
        center,
        radius: RadiusFunction,
        radius_gradient: RadiusFunction | None = None,
        fd_step: float = 1e-6,
        **kwargs,
    ):
        super().__init__(center, **kwargs)
        self.radius = radius
        self.radius_gradient = radius_gradient
        self.fd_step = float(fd_step)
        probe = np.asarray(radius(np.eye(self.dim)), dtype=float)
        if probe.shape != (self.dim,) or not np.all(probe > 0):
            raise ObstacleSpecError("radius", probe.tolist(), "R(u) must map (N, d) to (N,) > 0")

    @classmethod
    def polar(
        cls,
        center,
        radius: Callable[[np.ndarray], np.ndarray],
        dradius: Callable[[np.ndarray], np.ndarray],
        **kwargs,
    ) -> StarShaped:
        """2-D star from ``R(θ)`` and ``R'(θ)`` (θ [rad] in the obstacle frame)."""

        def r_of_u(U: np.ndarray) -> np.ndarray:
            return radius(np.arctan2(U[:, 1], U[:, 0]))

        def grad_of_u(U: np.ndarray) -> np.ndarray:
            th = np.arctan2(U[:, 1], U[:, 0])
            return dradius(th)[:, None] * np.stack([-np.sin(th), np.cos(th)], axis=1)

        return cls(center, r_of_u, grad_of_u, **kwargs)

    def _tangential_gradient(self, U: np.ndarray) -> np.ndarray:
        if self.radius_gradient is not None:
            G = np.asarray(self.radius_gradient(U), dtype=float)
            return G - np.einsum("ij,ij->i", G, U)[:, None] * U
        h, n, d = self.fd_step, U.shape[0], self.dim
        E = np.eye(d) * h
        P = (U[:, None, :] + E[None]).reshape(-1, d)
        M = (U[:, None, :] - E[None]).reshape(-1, d)
        P /= np.linalg.norm(P, axis=1)[:, None]
        M /= np.linalg.norm(M, axis=1)[:, None]
        return (self.radius(P) - self.radius(M)).reshape(n, d) / (2.0 * h)

    def _radial(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rho = np.maximum(np.linalg.norm(Y, axis=1), _TINY)
        U = Y / rho[:, None]
        R = np.asarray(self.radius(U), dtype=float)
        gt = self._tangential_gradient(U)
        g = rho / R
        grad = (U - gt / R[:, None]) / R[:, None]
        return g, grad
