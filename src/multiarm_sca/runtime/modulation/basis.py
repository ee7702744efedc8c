"""The modulation matrix ``M = E D E⁻¹`` of one obstacle, explicitly and in closed form.

Basis ``E = [e₀, e₁ … e_{d−1}]``: ``e₀ = n`` (orthonormal basis, Khansari & Billard 2012) or
``e₀ = r = (x − x_ref)/‖x − x_ref‖`` (reference-direction basis, Huber, Billard & Slotine
2019); ``e₁ … e_{d−1}`` is an orthonormal basis of the tangent hyperplane ``n⊥`` (here the last
d − 1 columns of the Householder reflection that maps the first axis to n, any d).
``D = diag(λ₀, λ_t, …, λ_t)``.

Closed form used at run time: since all tangent eigenvalues are equal, writing
``f = a e₀ + T b`` with T ⊥ n gives ``a = nᵀf / nᵀe₀`` and

    M f = λ_t f + (λ₀ − λ_t) (nᵀf / nᵀe₀) e₀

— O(d) per point, no basis and no inverse (``nᵀr > 0`` for a star-shaped obstacle, which is
what makes E invertible).
"""

from __future__ import annotations

import numpy as np


def tangent_basis(normals: np.ndarray) -> np.ndarray:
    """Orthonormal bases of ``n⊥``: unit normals (N, d) -> (N, d, d − 1).

    Householder: ``H = I − 2 v vᵀ / vᵀv`` with ``v = n − s e₁``, ``s = −sign(n₁)``, maps ``e₁``
    to ``s n``, so its columns 2..d are orthonormal and orthogonal to n.
    """
    N = np.asarray(normals, dtype=float)
    d = N.shape[1]
    s = np.where(N[:, 0] >= 0, -1.0, 1.0)
    V = N.copy()
    V[:, 0] -= s
    vv = np.einsum("ij,ij->i", V, V)
    H = np.eye(d)[None] - 2.0 * V[:, :, None] * V[:, None, :] / vv[:, None, None]
    return H[:, :, 1:]


def build_basis(normals: np.ndarray, first: np.ndarray) -> np.ndarray:
    """``E = [e₀, T]`` (N, d, d) with e₀ = ``first`` (n or r) and T = :func:`tangent_basis`."""
    T = tangent_basis(normals)
    return np.concatenate([np.asarray(first, dtype=float)[:, :, None], T], axis=2)


def build_modulation_matrix(
    normals: np.ndarray, first: np.ndarray, lam0: np.ndarray, lam_t: np.ndarray
) -> np.ndarray:
    """``M = E D E⁻¹`` (N, d, d), explicitly (for inspection and tests)."""
    E = build_basis(normals, first)
    d = E.shape[1]
    D = np.repeat(np.asarray(lam_t, dtype=float)[:, None], d, axis=1)
    D[:, 0] = lam0
    return np.einsum("nij,nj,njk->nik", E, D, np.linalg.inv(E))


def apply_modulation(
    F: np.ndarray, normals: np.ndarray, first: np.ndarray, lam0: np.ndarray, lam_t: np.ndarray
) -> np.ndarray:
    """``M f`` in closed form (N, d): ``λ_t f + (λ₀ − λ_t)(nᵀf / nᵀe₀) e₀``."""
    s = np.einsum("ij,ij->i", normals, F)
    return modulate(F, s, np.einsum("ij,ij->i", normals, first), first, lam0, lam_t)


def modulate(
    F: np.ndarray,
    s: np.ndarray,
    den: np.ndarray,
    first: np.ndarray,
    lam0: np.ndarray,
    lam_t: np.ndarray,
) -> np.ndarray:
    """``λ_t f + (λ₀ − λ_t)(s / den) e₀`` from ``s = nᵀf`` and ``den = nᵀe₀`` already at hand
    (any leading shape: F, first (..., d); s, den, λ (...))."""
    return lam_t[..., None] * F + ((lam0 - lam_t) * s / den)[..., None] * first
