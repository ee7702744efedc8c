"""A nominal DS modulated around obstacles: ``ẋ = M(x) (f(x) − ẋ_o) + ẋ_o``, batched.

For each obstacle i at a point x: Γⁱ, normal nⁱ, reference direction rⁱ, weight wⁱ (see
:mod:`.weights`) and the eigenvalues (``ρ`` reactivity, ``c`` repulsion of the obstacle,
``Γ̂ = max(Γ, 1/2)``)

    λ₀ = 1 − c wⁱ / Γ̂^{1/ρ}    (velocity towards the obstacle, nᵀv < 0)
    λ_t = 1 + wⁱ / Γ̂^{1/ρ}

For a velocity moving away (nᵀv ≥ 0): with ``tail_effect=True`` (the original) the obstacle
still modulates it, with ``λ₀ = |1 − wⁱ/Γ̂^{1/ρ}|`` (the repulsion only ever acts on velocities
towards the obstacle, and a velocity moving away is never turned into one moving towards);
with ``tail_effect=False`` the obstacle leaves it alone (``M = I``).

Inside an obstacle (Γ < 1, reached only through the error of a time discretisation) the same
formulas hold without clamping at Γ = 1: λ₀ < 0 for velocities towards the obstacle, so the
flow pushes the state back out instead of leaving it inside (the field stays continuous across
the surface; ``Γ̂ ≥ 1/2`` only bounds it deep inside).

The towards/away test is made on the velocity that this obstacle modulates, *before* its
modulation, so a velocity towards the obstacle is always modulated, whatever ρ and c: the
normal component becomes ``nᵀ(M v) = λ₀ nᵀv`` (both bases), which is 0 on the surface for
c = 1 and > 0 (pushed away) for c > 1.

Combinations (``combination=``):

* ``"product"`` (Khansari & Billard 2012): ``ẋ = Mᴷ ⋯ M¹ (f − ẋ̃_o) + ẋ̃_o``, with the
  weighted obstacle velocity ``ẋ̃_o = Σ wⁱ ẋ_oⁱ(x)``.
* ``"directional"`` (Huber et al. 2019): each obstacle modulates alone (weight 1),
  ``vⁱ = Mⁱ (f − ẋ_oⁱ) + ẋ_oⁱ``, and the vⁱ are blended by :func:`.directional_weighted_sum`
  with inverse-distance weights.

Bases (``basis=``): ``"normal"`` E = [n, e…] (Khansari & Billard 2012) or ``"reference"``
E = [r, e…] (Huber et al. 2019, no spurious fixed points on star-shaped surfaces).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from multiarm_sca.runtime.modulation.basis import build_modulation_matrix
from multiarm_sca.runtime.modulation.directional import directional_weighted_sum
from multiarm_sca.runtime.modulation.errors import DimensionError, ObstacleSpecError
from multiarm_sca.runtime.modulation.obstacle import _TINY, Obstacle, as_points
from multiarm_sca.runtime.modulation.weights import inverse_distance_weights, product_weights

#: a nominal DS: (N, d) -> (N, d)
VectorField = Callable[[np.ndarray], np.ndarray]

BASES = ("reference", "normal")
#: floor of Γ in the eigenvalues (bounds the field deep inside an obstacle)
_GAMMA_MIN = 0.5
COMBINATIONS = ("product", "directional")


class ModulatedDS:
    """Nominal DS ``f`` modulated around ``obstacles`` (all of the same dimension d).

    Args:
        nominal: ``f``: (N, d) -> (N, d) (e.g. :class:`.LinearDS`).
        obstacles: list of :class:`.Obstacle` (may be empty: then ``ẋ = f``); the list can be
            changed later through the ``obstacles`` attribute.
        basis: ``"reference"`` (default) or ``"normal"``.
        combination: ``"product"`` (default) or ``"directional"``.
        tail_effect: True (default) keeps the original tail effect; False: no modulation once
            moving away from an obstacle.
    """

    def __init__(
        self,
        nominal: VectorField,
        obstacles: Sequence[Obstacle] = (),
        *,
        basis: str = "reference",
        combination: str = "product",
        tail_effect: bool = True,
    ):
        if basis not in BASES:
            raise ObstacleSpecError("basis", basis, f"choose one of {BASES}")
        if combination not in COMBINATIONS:
            raise ObstacleSpecError("combination", combination, f"choose one of {COMBINATIONS}")
        dims = {o.dim for o in obstacles}
        if len(dims) > 1:
            raise DimensionError("obstacles", "one common dimension", sorted(dims))
        self.nominal = nominal
        self.obstacles = list(obstacles)
        self.basis = basis
        self.combination = combination
        self.tail_effect = bool(tail_effect)

    # ---------------------------------------------------------------- evaluation
    def __call__(self, X: np.ndarray, t: float | None = None) -> np.ndarray:
        return self.evaluate(X, t)

    def set_time(self, t: float) -> None:
        """Move every obstacle that has a motion to time ``t`` [s]."""
        for o in self.obstacles:
            o.at_time(t)

    def evaluate(self, X: np.ndarray, t: float | None = None) -> np.ndarray:
        """Modulated velocities (N, d) at the points X (N, d); ``t`` [s] moves the obstacles
        with their motions first (None: use their current state)."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2:
            raise DimensionError("points", "(N, d)", X.shape)
        if t is not None:
            self.set_time(t)
        F = np.asarray(self.nominal(X), dtype=float)
        if not self.obstacles:
            return F
        geo = self._geometry(X)
        if self.combination == "product":
            return self._product(F, *geo)
        return self._directional(F, *geo)

    def velocity(self, x: np.ndarray, t: float | None = None) -> np.ndarray:
        """Modulated velocity (d,) at one point x (d,)."""
        return self.evaluate(np.asarray(x, dtype=float).reshape(1, -1), t)[0]

    def gammas(self, X: np.ndarray, t: float | None = None) -> np.ndarray:
        """Γ of every obstacle at X: (N, K)."""
        if t is not None:
            self.set_time(t)
        if not self.obstacles:
            return np.empty((np.asarray(X).reshape(-1, np.shape(X)[-1]).shape[0], 0))
        return np.stack([o.gamma(X) for o in self.obstacles], axis=1)

    def modulation_matrix(self, x: np.ndarray, t: float | None = None) -> np.ndarray:
        """The matrix (d, d) applied to ``f(x) − ẋ̃_o`` at one point (product combination):
        ``Mᴷ ⋯ M¹``, each ``Mⁱ = E D E⁻¹`` built explicitly (for inspection and tests)."""
        X = as_points(x, self.obstacles[0].dim if self.obstacles else np.size(x))[:1]
        if t is not None:
            self.set_time(t)
        d = X.shape[1]
        out = np.eye(d)
        if not self.obstacles:
            return out
        G, N, E0, W, vo = self._geometry(X)
        V = np.asarray(self.nominal(X), dtype=float)
        if vo is not None:
            V = V - vo
        for i, o in enumerate(self.obstacles):
            lam0, lam_t = self._eigenvalues(o, V, G[:, i], N[i], W[:, i])
            Mi = build_modulation_matrix(N[i], E0[i], lam0, lam_t)[0]
            V = V @ Mi.T
            out = Mi @ out
        return out

    # ---------------------------------------------------------------- internals
    def _geometry(self, X: np.ndarray):
        """Γ (N, K), normals (K, N, d), first basis vectors (K, N, d), weights (N, K) and the
        weighted obstacle velocity (N, d) (product) or the per-obstacle velocities (K, N, d)."""
        k = len(self.obstacles)
        G = np.empty((X.shape[0], k))
        N = np.empty((k, *X.shape))
        E0 = N if self.basis == "normal" else np.empty_like(N)
        for i, o in enumerate(self.obstacles):
            g, grad = o._gamma_and_gradient(X)
            G[:, i] = g
            norm = np.sqrt(np.einsum("ij,ij->i", grad, grad))
            np.divide(grad, np.maximum(norm, _TINY)[:, None], out=N[i])
            if E0 is not N:
                D = X - o.center
                norm = np.sqrt(np.einsum("ij,ij->i", D, D))
                np.divide(D, np.maximum(norm, _TINY)[:, None], out=E0[i])
        moving = [i for i, o in enumerate(self.obstacles) if o.is_moving]
        if self.combination == "product":
            W = product_weights(G)
            vo = np.zeros_like(X) if moving else None
            for i in moving:
                vo += W[:, i : i + 1] * self.obstacles[i].point_velocity(X)
            return G, N, E0, W, vo
        W = inverse_distance_weights(G)
        Vo: list[np.ndarray | None] = [None] * k
        for i in moving:
            Vo[i] = self.obstacles[i].point_velocity(X)
        return G, N, E0, W, Vo

    def _eigenvalues(
        self, o: Obstacle, V: np.ndarray, gamma: np.ndarray, normal: np.ndarray, w: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(λ₀, λ_t) (N,) of obstacle ``o`` for the velocities V it modulates (module doc)."""
        inv = w / np.maximum(gamma, _GAMMA_MIN) ** (1.0 / o.reactivity)
        towards = np.einsum("ij,ij->i", normal, V) < 0.0
        if self.tail_effect:
            lam0 = np.where(towards, 1.0 - o.repulsion * inv, np.abs(1.0 - inv))
            return lam0, 1.0 + inv
        lam0 = np.where(towards, 1.0 - o.repulsion * inv, 1.0)
        return lam0, np.where(towards, 1.0 + inv, 1.0)

    def _modulate(self, i: int, V, G, N, E0, W) -> np.ndarray:
        o = self.obstacles[i]
        lam0, lam_t = self._eigenvalues(o, V, G[:, i], N[i], W)
        den = np.einsum("ij,ij->i", N[i], E0[i])
        # nᵀe₀ = 0 only at the reference point of a boundary, where λ₀ = λ_t = 1: drop that term
        den[np.abs(den) < _TINY] = np.inf
        a = np.einsum("ij,ij->i", N[i], V) / den
        return lam_t[:, None] * V + ((lam0 - lam_t) * a)[:, None] * E0[i]

    def _product(self, F, G, N, E0, W, vo) -> np.ndarray:
        V = F if vo is None else F - vo
        for i in range(len(self.obstacles)):
            V = self._modulate(i, V, G, N, E0, W[:, i])
        return V if vo is None else V + vo

    def _directional(self, F, G, N, E0, W, Vo) -> np.ndarray:
        ones = np.ones(F.shape[0])
        Vs = np.empty((len(Vo), *F.shape))
        for i, vo in enumerate(Vo):
            if vo is None:
                Vs[i] = self._modulate(i, F, G, N, E0, ones)
            else:
                Vs[i] = self._modulate(i, F - vo, G, N, E0, ones) + vo
        return directional_weighted_sum(F, Vs, W)
