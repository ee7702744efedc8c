"""Distances between key points: the optional second part of a model's input x = ψ(φ).

A Γ model of an arm pair reads the key points of its two arms, ``φ_c = φ(q)[columns]`` (points
``p_0 … p_{m−1}``, stacked ``[x, y, z]``), and, if its ``distance_pairs`` are not empty, the
distances between the listed points::

    ψ(φ_c) = [φ_c ; d_1 … d_k],    d_l = ‖p_{i_l} − p_{j_l}‖                  [m]
    ∂d_l/∂p_{i_l} = u_l,  ∂d_l/∂p_{j_l} = −u_l,   u_l = (p_{i_l} − p_{j_l}) / d_l

Collision is a matter of distances between the links of different arms, and the distances of
every key point of one arm to every key point of the other (:func:`inter_arm_pairs`) make the
boundary much simpler for an RBF model than the coordinates alone. The same functions compute
them for training and at run time.

A *proximity* input replaces the coordinates and the raw distances with

    ψ(φ_c) = [π_1 … π_k],    π_l = exp(−d_l / λ),    ∂π_l/∂d_l = −π_l / λ     (λ [m] > 0)

(:func:`with_proximities`, :class:`DistanceMap`): 1 at contact of the two points, e⁻¹ at λ,
about 0 for far pairs. The boundary is decided by the few pairs that come within a link's
radius of each other; the exponential resolves those and lets the far ones fade, where raw
distances of far pairs spread the kernel's length scale over metres that do not matter.
"""

from __future__ import annotations

import numpy as np

#: distances below this [m] are treated as this in the gradient (coincident points)
MIN_DISTANCE = 1e-9


def no_pairs() -> np.ndarray:
    """The empty (0, 2) int64 pair list: ψ is the key points alone."""
    return np.zeros((0, 2), dtype=np.int64)


def inter_arm_pairs(n_a: int, n_b: int) -> np.ndarray:
    """(n_a·n_b, 2) int64 point-index pairs ``(i, n_a + j)``: every key point of the first arm
    (points 0…n_a−1 of φ_c) with every key point of the second (points n_a…n_a+n_b−1)."""
    i, j = np.meshgrid(np.arange(n_a), n_a + np.arange(n_b), indexing="ij")
    return np.stack([i.ravel(), j.ravel()], axis=1).astype(np.int64)


def check_pairs(pairs: np.ndarray, n_points: int) -> str | None:
    """What is wrong with ``pairs`` for ``n_points`` points (None if nothing)."""
    pairs = np.asarray(pairs)
    if pairs.ndim != 2 or pairs.shape[1] != 2:
        return f"distance pairs have shape {pairs.shape}, expected (k, 2)"
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n_points):
        return f"distance pairs index points outside 0…{n_points - 1}"
    if np.any(pairs[:, 0] == pairs[:, 1]):
        return "a distance pair joins a point to itself"
    return None


def point_distances(F: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Distances of a batch: F (N, 3m) key points → (N, k) [m], computed in float64."""
    P = np.asarray(F, dtype=np.float64).reshape(len(F), -1, 3)
    D = P[:, pairs[:, 0]] - P[:, pairs[:, 1]]
    return np.sqrt(np.einsum("nkc,nkc->nk", D, D))


#: rows per block in :func:`with_distances` (bounded temporary memory)
BLOCK_ROWS = 65536


def with_distances(F: np.ndarray, pairs: np.ndarray, dtype=None) -> np.ndarray:
    """ψ of a batch: ``[F, point_distances(F, pairs)]`` (N, 3m + k), dtype of F by default;
    computed in blocks of ``BLOCK_ROWS`` rows (float64 inside)."""
    dtype = dtype or F.dtype
    n_in = F.shape[1]
    out = np.empty((len(F), n_in + len(pairs)), dtype=dtype)
    for s in range(0, len(F), BLOCK_ROWS):
        block = F[s : s + BLOCK_ROWS]
        out[s : s + len(block), :n_in] = block
        if len(pairs):
            out[s : s + len(block), n_in:] = point_distances(block, pairs)
    return out


#: the proximity length λ [m] of new proximity inputs (``exp(−d/λ)``)
DEFAULT_PROXIMITY_LENGTH = 0.1


def check_proximity_length(length: float) -> str | None:
    """What is wrong with a proximity length λ (None if nothing; 0 means raw distances)."""
    if not (np.isfinite(length) and length >= 0.0):
        return f"proximity length must be a finite number ≥ 0 [m], got {length!r}"
    return None


def with_proximities(F: np.ndarray, pairs: np.ndarray, length: float, dtype=None) -> np.ndarray:
    """ψ of a batch of a proximity input: ``exp(−point_distances(F, pairs) / length)``
    (N, k), dtype of F by default; in blocks of ``BLOCK_ROWS`` rows (float64 inside)."""
    dtype = dtype or F.dtype
    out = np.empty((len(F), len(pairs)), dtype=dtype)
    for s in range(0, len(F), BLOCK_ROWS):
        block = F[s : s + BLOCK_ROWS]
        out[s : s + len(block)] = np.exp(point_distances(block, pairs) / -float(length))
    return out


class DistanceMap:
    """ψ for one vector at a time with preallocated buffers (run time).

    Args:
        pairs: (k, 2) point-index pairs.
        n_in: length of φ_c (3 × number of points).
        length: proximity length λ [m]: :meth:`values` gives ``exp(−d/λ)``; 0: the distances.
    """

    def __init__(self, pairs: np.ndarray, n_in: int, length: float = 0.0):
        self.pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
        self.n_in = int(n_in)
        self.length = float(length)
        self.k = len(self.pairs)
        m = self.n_in // 3
        # S (k, m): +1 at i_l, −1 at j_l, so that p_i − p_j = S P and ∂h/∂P = Sᵀ (g_d ⊙ U)
        S = np.zeros((self.k, m))
        S[np.arange(self.k), self.pairs[:, 0]] = 1.0
        S[np.arange(self.k), self.pairs[:, 1]] -= 1.0
        self._S = S
        self._ST = np.ascontiguousarray(S.T)
        self._D = np.empty((self.k, 3))
        self._D2 = np.empty((self.k, 3))
        self._ones = np.ones(3)
        self._d = np.empty(self.k)
        self._pi = np.empty(self.k)
        self._w = np.empty(self.k)
        self._w_col = self._w.reshape(-1, 1)
        self._Uw = np.empty((self.k, 3))
        self._gP = np.empty((m, 3))
        self._gP_flat = self._gP.reshape(-1)

    def values(self, phi_c: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the k distances of φ_c (or, with a proximity length, their proximities) into
        ``out`` (k,) and keep what the pullback needs."""
        D = self._D
        np.dot(self._S, phi_c.reshape(-1, 3), out=D)  # p_i − p_j
        np.multiply(D, D, out=self._D2)
        d = self._d
        np.dot(self._D2, self._ones, out=d)  # ‖p_i − p_j‖² (a dot: cheaper than a reduction)
        np.sqrt(d, out=d)
        if self.length > 0.0:
            np.multiply(d, -1.0 / self.length, out=out)
            np.exp(out, out=out)
            self._pi[:] = out  # for the pullback
        else:
            out[:] = d
        return out

    def pullback(self, g_d: np.ndarray, g_phi: np.ndarray) -> np.ndarray:
        """Add ``Σ_l g_d[l] ∂ψ_l/∂φ_c = Sᵀ((g_d ∂ψ_l/∂d_l / d) ⊙ (p_i − p_j))`` to ``g_phi``
        (n_in,) in place, for the φ_c of the last :meth:`values` call (∂ψ_l/∂d_l is 1 for a
        distance, −π_l/λ for a proximity)."""
        w = self._w
        np.maximum(self._d, MIN_DISTANCE, out=w)
        np.divide(g_d, w, out=w)
        if self.length > 0.0:
            np.multiply(w, self._pi, out=w)
            np.multiply(w, -1.0 / self.length, out=w)
        np.multiply(self._D, self._w_col, out=self._Uw)
        np.dot(self._ST, self._Uw, out=self._gP)
        g_phi += self._gP_flat
        return g_phi
