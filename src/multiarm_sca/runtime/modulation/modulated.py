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
  weighted obstacle velocity ``ẋ̃_o = Σ wⁱ φⁱ ẋ_oⁱ(x)``.
* ``"directional"`` (Huber et al. 2019): each obstacle modulates alone (weight 1),
  ``vⁱ = Mⁱ (f − φⁱ ẋ_oⁱ) + φⁱ ẋ_oⁱ``, and the vⁱ are blended by
  :func:`.directional_weighted_sum` with inverse-distance weights.

``ẋ_oⁱ(x) = v + Ω (x − c)`` is the rigid-body velocity of obstacle i at x, faded by
``φⁱ = min(1, 1/Γⁱ^{1/ρ})``: φ = 1 on the surface, so the relative normal velocity there is
still ``λ₀ nᵀ(f − ẋ_oⁱ) = 0`` (impenetrable), and φ → 0 far away, so that an obstacle moving
or spinning far from the robot does not shift its attractor (without the fade, the residual
``(M − I) ẋ_o`` of a rotating obstacle grows with the distance).

Bases (``basis=``): ``"normal"`` E = [n, e…] (Khansari & Billard 2012) or ``"reference"``
E = [r, e…] (Huber et al. 2019, no spurious fixed points on star-shaped surfaces).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from operator import add, mul, sub

import numpy as np

from multiarm_sca.runtime.modulation.basis import build_modulation_matrix, modulate
from multiarm_sca.runtime.modulation.directional import directional_weighted_sum
from multiarm_sca.runtime.modulation.errors import DimensionError, ObstacleSpecError
from multiarm_sca.runtime.modulation.geometry import gammas_and_normals, reference_directions
from multiarm_sca.runtime.modulation.obstacle import _TINY, Obstacle, as_points
from multiarm_sca.runtime.modulation.weights import (
    _G_FLOOR,
    inverse_distance_weights,
    product_weights,
)

#: a nominal DS: (N, d) -> (N, d)
VectorField = Callable[[np.ndarray], np.ndarray]

BASES = ("reference", "normal")
COMBINATIONS = ("product", "directional")
#: floor of Γ in the eigenvalues (bounds the field deep inside an obstacle)
_GAMMA_MIN = 0.5
#: the product combination runs on Python floats, point by point, for one point or when
#: points × obstacles is at most this (measured: below it the numpy call overhead dominates)
_SMALL_WORK = 6
#: ... and for a single point up to this many obstacles (the weights cost K² on floats)
_SMALL_SINGLE = 12


class ModulatedDS:
    """Nominal DS ``f`` modulated around ``obstacles`` (all of the same dimension d).

    Args:
        nominal: ``f``: (N, d) -> (N, d) (e.g. :class:`.nominal.LinearDS`).
        obstacles: list of :class:`.Obstacle` (may be empty: then ``ẋ = f``); the list can be
            changed later through the ``obstacles`` attribute.
        basis: ``"reference"`` (default) or ``"normal"``.
        combination: ``"product"`` (default) or ``"directional"``.
        tail_effect: True (default) keeps the original tail effect; False: no modulation once
            moving away from an obstacle.

    ``evaluate(X, t)`` is the batched call; with the product combination, a single point (or
    a few points with few obstacles) is evaluated on Python floats instead, where numpy's
    per-call overhead would dominate (same formulas; the tests check both agree to 1e-12).
    Obstacle states can be changed between calls (``set_state``, attributes) at no cost.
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
        if X.shape[1] != self.obstacles[0].dim:
            raise DimensionError("points", self.obstacles[0].dim, X.shape)
        if self.combination == "product":
            n = X.shape[0]
            k = len(self.obstacles)
            if n * k <= _SMALL_WORK or (n == 1 and k <= _SMALL_SINGLE):
                Fl = F.tolist()
                out = [self._product_point(x, Fl[p]) for p, x in enumerate(X.tolist())]
                return np.array(out, dtype=float).reshape(X.shape)
            return self._product(F, X)
        return self._directional(F, X)

    def velocity(self, x: np.ndarray, t: float | None = None) -> np.ndarray:
        """Modulated velocity (d,) at one point x (d,)."""
        return self.evaluate(np.asarray(x, dtype=float).reshape(1, -1), t)[0]

    def gammas(self, X: np.ndarray, t: float | None = None) -> np.ndarray:
        """Γ of every obstacle at X: (N, K)."""
        if t is not None:
            self.set_time(t)
        X = np.asarray(X, dtype=float).reshape(-1, np.shape(X)[-1])
        if not self.obstacles:
            return np.empty((X.shape[0], 0))
        return gammas_and_normals(self.obstacles, as_points(X, self.obstacles[0].dim))[0].T

    def modulation_matrix(self, x: np.ndarray, t: float | None = None) -> np.ndarray:
        """The matrix (d, d) applied to ``f(x) − ẋ̃_o`` at one point (product combination):
        ``Mᴷ ⋯ M¹``, each ``Mⁱ = E D E⁻¹`` built explicitly (for inspection and tests)."""
        if t is not None:
            self.set_time(t)
        if not self.obstacles:
            return np.eye(np.size(x))
        X = as_points(x, self.obstacles[0].dim)[:1]
        G, N, E0, _ = self._geometry(X)
        W = product_weights(G.T).T
        inv, rep = self._inverse_gamma(G, W)
        V = np.asarray(self.nominal(X), dtype=float)[0] - self._weighted_velocity(X, G, W)[0]
        out = np.eye(X.shape[1])
        for i in range(len(self.obstacles)):
            lam0, lam_t = self._eigenvalues(N[i, 0] @ V < 0.0, inv[i], rep[i])
            Mi = build_modulation_matrix(N[i], E0[i], lam0, lam_t)[0]
            V = Mi @ V
            out = Mi @ out
        return out

    # ---------------------------------------------------------------- internals
    def _geometry(self, X: np.ndarray):
        """Γ (K, N), normals (K, N, d), first basis vectors e₀ (K, N, d) and nᵀe₀ (K, N)."""
        G, N = gammas_and_normals(self.obstacles, X)
        E0 = N if self.basis == "normal" else reference_directions(self.obstacles, X)
        den = np.einsum("knd,knd->kn", N, E0)
        # nᵀe₀ = 0 only at the reference point of a boundary, where λ₀ = λ_t = 1: drop that term
        den[np.abs(den) < _TINY] = np.inf
        return G, N, E0, den

    def _inverse_gamma(self, G: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``w/Γ̂^{1/ρ}`` (K, N) and the repulsions (K, 1)."""
        rho = np.array([[o.reactivity] for o in self.obstacles])
        rep = np.array([[o.repulsion] for o in self.obstacles])
        Gh = np.maximum(G, _GAMMA_MIN)
        return W / (Gh if np.all(rho == 1.0) else Gh ** (1.0 / rho)), rep

    def _eigenvalues(self, towards, inv, rep) -> tuple[np.ndarray, np.ndarray]:
        """(λ₀, λ_t) from the towards mask, ``w/Γ̂^{1/ρ}`` and the repulsion (module doc)."""
        if self.tail_effect:
            return np.where(towards, 1.0 - rep * inv, np.abs(1.0 - inv)), 1.0 + inv
        return np.where(towards, 1.0 - rep * inv, 1.0), np.where(towards, 1.0 + inv, 1.0)

    def _faded_velocities(self, X: np.ndarray, G: np.ndarray) -> np.ndarray:
        """``φⁱ ẋ_oⁱ(x)`` (K, N, d), ``φ = min(1, Γ^{−1/ρ})`` (zeros for an obstacle at rest)."""
        Vo = np.zeros((len(self.obstacles), *X.shape))
        for i, o in enumerate(self.obstacles):
            if o.is_moving:
                fade = np.minimum(1.0, G[i] ** (-1.0 / o.reactivity))
                Vo[i] = fade[:, None] * o.point_velocity(X)
        return Vo

    def _weighted_velocity(self, X: np.ndarray, G: np.ndarray, W: np.ndarray) -> np.ndarray:
        """``ẋ̃_o = Σ wⁱ φⁱ ẋ_oⁱ(x)`` (N, d) (zeros when nothing moves)."""
        return np.einsum("kn,knd->nd", W, self._faded_velocities(X, G))

    def _product(self, F: np.ndarray, X: np.ndarray) -> np.ndarray:
        G, N, E0, den = self._geometry(X)
        W = product_weights(G.T).T
        inv, rep = self._inverse_gamma(G, W)
        moving = any(o.is_moving for o in self.obstacles)
        vo = self._weighted_velocity(X, G, W) if moving else None
        V = F if vo is None else F - vo
        for i in range(len(self.obstacles)):
            s = np.einsum("nd,nd->n", N[i], V)
            lam0, lam_t = self._eigenvalues(s < 0.0, inv[i], rep[i])
            V = modulate(V, s, den[i], E0[i], lam0, lam_t)
        return V if vo is None else V + vo

    def _product_point(self, x: list[float], f: list[float]) -> list[float]:
        """The product combination at one point on Python floats: for a few points this costs
        less than the rounds of numpy calls of :meth:`_product` (same formulas)."""
        obs = self.obstacles
        geo = []
        for o in obs:
            g, grad = o._point_gamma_and_gradient(x)
            nn = max(math.sqrt(sum(map(mul, grad, grad))), _TINY)
            n = [a / nn for a in grad]
            if self.basis == "normal":
                e = n
            else:
                d = list(map(sub, x, o._c_list))
                dn = max(math.sqrt(sum(map(mul, d, d))), _TINY)
                e = [a / dn for a in d]
            den = sum(map(mul, n, e))
            geo.append((g, n, e, den if abs(den) >= _TINY else math.inf))
        gm = [max(g - 1.0, _G_FLOOR) for g, *_ in geo]
        k = len(obs)
        w = [1.0] * k
        for i in range(k):
            for j in range(k):
                if j != i:
                    w[i] *= gm[j] / (gm[j] + gm[i])
        vo = [0.0] * len(x)
        for i, o in enumerate(obs):
            if o.is_moving:
                wf = w[i] * min(1.0, geo[i][0] ** (-1.0 / o.reactivity))
                vo = [a + wf * b for a, b in zip(vo, o._point_velocity(x), strict=True)]
        v = list(map(sub, f, vo))
        tail = self.tail_effect
        for i, o in enumerate(obs):
            g, n, e, den = geo[i]
            inv = w[i] / max(g, _GAMMA_MIN) ** (1.0 / o.reactivity)
            s = sum(map(mul, n, v))
            if s < 0.0:
                lam0, lam_t = 1.0 - o.repulsion * inv, 1.0 + inv
            elif tail:
                lam0, lam_t = abs(1.0 - inv), 1.0 + inv
            else:
                continue  # moving away, no tail effect: M = I
            c = (lam0 - lam_t) * s / den
            v = [lam_t * a + c * b for a, b in zip(v, e, strict=True)]
        return list(map(add, v, vo))

    def _directional(self, F: np.ndarray, X: np.ndarray) -> np.ndarray:
        G, N, E0, den = self._geometry(X)
        inv, rep = self._inverse_gamma(G, np.ones_like(G))
        Vo = self._faded_velocities(X, G)
        Vrel = F[None] - Vo
        s = np.einsum("knd,knd->kn", N, Vrel)
        lam0, lam_t = self._eigenvalues(s < 0.0, inv, rep)
        Vs = modulate(Vrel, s, den, E0, lam0, lam_t) + Vo
        return directional_weighted_sum(F, Vs, inverse_distance_weights(G.T))
