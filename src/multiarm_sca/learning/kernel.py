"""RBF kernel blocks in float32 with BLAS, evaluated chunk by chunk on several threads.

The kernel of two scaled feature vectors is ``k(x, z) = exp(-γ ‖x − z‖²)``; a block is computed
as ``exp(2γ x·z − γ‖x‖² − γ‖z‖²)`` with one ``X @ Z.T`` product and precomputed squared norms,
so one block of N×B entries costs ``2·N·B·d`` flops and N·B exponentials.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

#: default number of rows per kernel block (a block of 8192×3000 float32 is 98 MB)
CHUNK_ROWS = 8192


@dataclass(frozen=True)
class Standardizer:
    """Affine map ``x = (φ − mean) / scale`` to the scaled feature space.

    Attributes:
        mean: (d,) feature mean [m].
        scale: (d,) feature standard deviation [m], > 0.
    """

    mean: np.ndarray
    scale: np.ndarray

    def transform(self, X: np.ndarray, dtype: type = np.float32) -> np.ndarray:
        """Scale a block of raw features; returns a new (n, d) array of ``dtype``."""
        out: np.ndarray = np.asarray(X, dtype=dtype) - self.mean.astype(dtype)
        out /= self.scale.astype(dtype)
        return out


def build_standardizer(X: np.ndarray, chunk_rows: int = 1 << 18) -> Standardizer:
    """Mean and standard deviation of the columns of X, accumulated in float64 chunk by chunk.

    Constant columns get scale 1 so that the map stays invertible.
    """
    n, d = X.shape
    s = np.zeros(d)
    s2 = np.zeros(d)
    for start in range(0, n, chunk_rows):
        block = np.asarray(X[start : start + chunk_rows], dtype=np.float64)
        s += block.sum(axis=0)
        s2 += np.square(block).sum(axis=0)
    mean = s / n
    var = np.maximum(s2 / n - mean**2, 0.0)
    scale = np.sqrt(var)
    scale[scale < 1e-12 * max(1.0, float(np.abs(mean).max()))] = 1.0
    return Standardizer(mean=mean, scale=scale)


class RBFBasis:
    """The basis vectors Z (scaled space) and γ, prepared for fast float32 kernel blocks."""

    def __init__(self, Z: np.ndarray, gamma: float):
        self.gamma = float(gamma)
        self.Z = np.ascontiguousarray(Z, dtype=np.float32)
        self._Z2g = (2.0 * self.gamma * self.Z).astype(np.float32)
        self._zn = (self.gamma * np.square(self.Z.astype(np.float64)).sum(axis=1)).astype(
            np.float32
        )

    @property
    def size(self) -> int:
        return self.Z.shape[0]

    def block(self, X: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Kernel block ``K[i, j] = exp(-γ ‖X[i] − Z[j]‖²)`` (float32, shape (n, B)).

        Args:
            X: (n, d) scaled features, float32.
            out: optional (n, B) float32 array (a view with unit column stride is fine).
        """
        X = np.asarray(X, dtype=np.float32)
        K = np.matmul(X, self._Z2g.T, out=out)
        xn = self.gamma * np.einsum("ij,ij->i", X, X, dtype=np.float32)
        K -= xn[:, None]
        K -= self._zn[None, :]
        np.minimum(K, 0.0, out=K)  # ‖x − z‖² ≥ 0: clip round-off
        np.exp(K, out=K)
        return K


def kernel_exact(X: np.ndarray, Z: np.ndarray, gamma: float) -> np.ndarray:
    """Float64 kernel block ``exp(-γ ‖X[i] − Z[j]‖²)`` (n, B)."""
    X = np.asarray(X, dtype=np.float64)
    Z = np.asarray(Z, dtype=np.float64)
    d2 = np.square(X).sum(axis=1)[:, None] + np.square(Z).sum(axis=1)[None, :] - 2.0 * (X @ Z.T)
    np.maximum(d2, 0.0, out=d2)
    return np.exp(-gamma * d2)


def decision_exact(
    X: np.ndarray, Z: np.ndarray, coef: np.ndarray, gamma: float, bias: float, rows: int = 2048
) -> np.ndarray:
    """``h(x) = Σ_j coef[j] exp(-γ ‖x − Z[j]‖²) + bias`` in float64 for scaled features X."""
    out = np.empty(X.shape[0])
    for s in range(0, X.shape[0], rows):
        out[s : s + rows] = kernel_exact(X[s : s + rows], Z, gamma) @ coef + bias
    return out


def chunk_slices(n: int, rows: int = CHUNK_ROWS) -> Iterator[slice]:
    for start in range(0, n, rows):
        yield slice(start, min(start + rows, n))


def map_chunks(
    func: Callable[[slice], object],
    n: int,
    n_jobs: int = 1,
    rows: int = CHUNK_ROWS,
    progress: Callable[[int], None] | None = None,
) -> Iterator:
    """Apply ``func`` to row slices of ``range(n)`` on ``n_jobs`` threads, results in order.

    numpy releases the GIL in BLAS and ufuncs, so threads scale; BLAS is limited to one
    thread per worker: multi-threaded OpenBLAS on a shared, loaded machine slows down by up to
    tenfold (spinning threads), while plain threads only share the cores. At most
    ``2·n_jobs`` chunks are in flight.
    """
    slices = list(chunk_slices(n, rows))
    if n_jobs <= 1:
        for sl in slices:
            yield func(sl)
            if progress:
                progress(sl.stop - sl.start)
        return
    with threadpool_limits(1), ThreadPoolExecutor(n_jobs) as ex:
        pending = []
        it = iter(slices)
        for sl in it:
            pending.append((sl, ex.submit(func, sl)))
            if len(pending) >= 2 * n_jobs:
                break
        while pending:
            sl, fut = pending.pop(0)
            res = fut.result()
            nxt = next(it, None)
            if nxt is not None:
                pending.append((nxt, ex.submit(func, nxt)))
            yield res
            if progress:
                progress(sl.stop - sl.start)
