"""Weighted directional sum of velocities (Huber, Billard & Slotine 2019).

Directions are averaged in the tangent space of the unit sphere at the direction of the
nominal velocity ``u_f = f/‖f‖`` (log map), then mapped back (exp map); magnitudes are averaged
linearly. For velocities ``vᵏ`` with weights ``wᵏ`` (Σ wᵏ = 1):

    κᵏ = arccos(uₖᵀu_f) · (uₖ − (uₖᵀu_f) u_f) / ‖uₖ − (uₖᵀu_f) u_f‖,     κ = Σ wᵏ κᵏ
    v  = (Σ wᵏ ‖vᵏ‖) · ( cos‖κ‖ u_f + sin‖κ‖ κ/‖κ‖ )

A velocity of weight 1 comes out unchanged, which is what keeps the surface impenetrable.
Where ``f = 0`` the plain weighted sum ``Σ wᵏ vᵏ`` is returned.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def _unit(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(V, axis=-1)
    return V / np.maximum(n, _EPS)[..., None], n


def directional_weighted_sum(F: np.ndarray, V: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Blend velocities V (K, N, d) with weights W (N, K) around the directions of F (N, d)."""
    uf, nf = _unit(F)
    U, nv = _unit(V)  # (K, N, d), (K, N)
    c = np.clip(np.einsum("knd,nd->kn", U, uf), -1.0, 1.0)
    P = U - c[..., None] * uf[None]
    pn = np.linalg.norm(P, axis=-1)
    scale = np.where(pn > _EPS, np.arccos(c) / np.maximum(pn, _EPS), 0.0)
    kappa = np.einsum("nk,kn,knd->nd", W, scale, P)
    kn = np.linalg.norm(kappa, axis=1)
    direction = np.cos(kn)[:, None] * uf + (np.sin(kn) / np.maximum(kn, _EPS))[:, None] * kappa
    out = np.einsum("nk,kn->n", W, nv)[:, None] * direction
    still = nf <= _EPS
    if np.any(still):
        out[still] = np.einsum("nk,knd->nd", W[still], V[:, still])
    return out
