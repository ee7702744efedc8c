"""The budgeted sparse kernel SVM: an RBF decision function with at most ``budget`` basis
vectors, fitted on millions of points in bounded memory.

Decision function (scaled features ``x = (φ − mean) / scale``)::

    h(x) = Σ_j β_j exp(−γ ‖x − z_j‖²) + b

Training minimises ``½ βᵀ K_BB β + C Σ_i max(0, 1 − y_i h(x_i))²`` over all N points:

1. an :class:`sklearn.svm.SVC` on a random subsample gives the initial basis (its support
   vectors, margin ones first, cut to ``init_fraction·budget``) and a warm start (Newton on
   the subsample);
2. each round streams all N points in chunks through float32 kernel blocks on ``n_jobs``
   threads, computes h, and keeps the kernel rows of the working set (points with
   ``y h < margin_keep``; the others have zero loss and gradient) in a cache of at most
   ``cache_size`` MB (a uniform random sample of it, with C scaled by 1/p, if it is larger);
3. while the basis is below budget, new basis vectors are drawn from the margin violators of
   the working set with probability ∝ their loss (greedy additions), their kernel columns
   appended to the cache;
4. exact Newton steps on the cached working set (:func:`~multiarm_sca.learning.newton.solve_newton`)
   fit β and b.

Each round costs one pass over the data (≈ 2·N·B·d flops + N·B exponentials) plus the Newton
steps on the working set (≈ |A|·B² flops each).
"""

from __future__ import annotations

import sys
import time
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.svm import SVC
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from multiarm_sca.learning.kernel import (
    CHUNK_ROWS,
    RBFBasis,
    Standardizer,
    chunk_slices,
    kernel_exact,
    map_chunks,
)
from multiarm_sca.learning.kernel_model import KernelExpansionMixin
from multiarm_sca.learning.newton import solve_newton


class BudgetedSVC(KernelExpansionMixin, ClassifierMixin, BaseEstimator):
    """Binary RBF-kernel SVM with a hard budget of basis vectors (scikit-learn estimator).

    Parameters:
        budget: maximum number of basis vectors B.
        gamma: RBF parameter γ in the standardised feature space, or ``"scale"`` (1/d).
        C: weight of the summed squared hinge loss.
        n_init: size of the subsample of the initial :class:`~sklearn.svm.SVC`.
        init_fraction: fraction of the budget taken from the subsample's support vectors;
            the rest is added greedily from margin violators.
        n_rounds: rounds of greedy additions (each one pass over the data).
        n_refine: extra passes (new working set + Newton) after the basis is complete.
        margin_keep: points with ``y h < margin_keep`` enter the working set.
        cache_size: memory [MB] for the kernel rows of the working set.
        max_newton: Newton steps per round.
        tol: relative decrease of the objective that stops Newton.
        hessian_rows: Newton Hessians are estimated from at most this many margin violators
            (None: all); the gradient always uses all of them.
        chunk_rows: rows per kernel block.
        n_jobs: threads for the kernel passes (None: 1, -1: all cores).
        random_state: seed of the subsample and of the greedy draws.
        verbose: 0 silent; 1 one progress bar on stderr for the whole fit (the points of
            every pass over the data, the current phase named beside it); 2 also one line
            per round (basis size, working set, Newton iterations and times) and a bar per
            pass that lasts longer than a second.

    Attributes:
        classes_: the two labels; ``decision_function > 0`` means ``classes_[1]``.
        n_features_in_: d.
        mean_, scale_: (d,) standardisation.
        gamma_: the γ used.
        basis_vectors_: (B, d) float64 basis in the scaled space.
        coef_: (B,) coefficients β.
        intercept_: b.
        n_basis_: B.
        history_: one dict per round (basis size, working set, violators, objective, times).
    """

    _parameter_constraints: dict = {  # noqa: RUF012 (scikit-learn convention)
        "budget": [Interval(Integral, 1, None, closed="left")],
        "gamma": [StrOptions({"scale"}), Interval(Real, 0, None, closed="neither")],
        "C": [Interval(Real, 0, None, closed="neither")],
        "n_init": [Interval(Integral, 2, None, closed="left")],
        "init_fraction": [Interval(Real, 0, 1, closed="right")],
        "n_rounds": [Interval(Integral, 0, None, closed="left")],
        "n_refine": [Interval(Integral, 0, None, closed="left")],
        "margin_keep": [Interval(Real, 1, None, closed="left")],
        "cache_size": [Interval(Real, 0, None, closed="neither")],
        "max_newton": [Interval(Integral, 1, None, closed="left")],
        "tol": [Interval(Real, 0, None, closed="left")],
        "hessian_rows": [Interval(Integral, 1, None, closed="left"), None],
        "chunk_rows": [Interval(Integral, 1, None, closed="left")],
        "n_jobs": [Integral, None],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        budget: int = 3000,
        gamma: float | str = "scale",
        C: float = 1.0,
        n_init: int = 10000,
        init_fraction: float = 0.5,
        n_rounds: int = 3,
        n_refine: int = 1,
        margin_keep: float = 1.5,
        cache_size: float = 3000.0,
        max_newton: int = 15,
        tol: float = 1e-4,
        hessian_rows: int | None = 50000,
        chunk_rows: int = CHUNK_ROWS,
        n_jobs: int | None = None,
        random_state=None,
        verbose: int = 0,
    ):
        self.budget = budget
        self.gamma = gamma
        self.C = C
        self.n_init = n_init
        self.init_fraction = init_fraction
        self.n_rounds = n_rounds
        self.n_refine = n_refine
        self.margin_keep = margin_keep
        self.cache_size = cache_size
        self.max_newton = max_newton
        self.tol = tol
        self.hessian_rows = hessian_rows
        self.chunk_rows = chunk_rows
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False
        return tags

    # ------------------------------------------------------------------ fit
    def fit(self, X, y, desc: str = "fit"):
        """Fit on features X (N, d) (float32 is used without a copy) and binary labels y.

        BLAS runs single-threaded inside; the parallel parts use ``n_jobs`` plain threads.
        ``desc`` names the progress bar (``verbose`` ≥ 1).
        """
        with threadpool_limits(1):
            return self._fit(X, y, desc)

    def _fit(self, X, y, desc: str):
        from multiarm_sca.progress import Progress

        X, y, y_idx, std = self._prepare_fit(X, y)  # checks the parameters and the data
        n_passes = self.n_rounds + self.n_refine + 1
        bar = Progress(
            n_passes * X.shape[0], desc, unit="pt", enabled=bool(self.verbose), scale=True
        )
        try:
            return self._fit_passes(X, y, y_idx, std, bar)
        finally:
            bar.close()

    def _fit_passes(self, X, y, y_idx, std, bar):
        ybin = np.where(y_idx == 1, 1.0, -1.0).astype(np.float32)
        n = X.shape[0]
        rng = check_random_state(self.random_state)
        n_jobs = _effective_jobs(self.n_jobs)
        budget = min(int(self.budget), n)
        self.history_ = []

        bar.step(f"initial SVC on {min(self.n_init, n)} rows")
        basis_idx, beta, bias = self._initial_basis(X, ybin, std, budget, rng)
        Z = std.transform(X[basis_idx])
        Kbb = kernel_exact(Z, Z, self.gamma_)
        cap = int(min(n, max(budget + 1, self.cache_size * 1e6 / (4.0 * budget))))
        cache = np.empty((cap, budget), dtype=np.float32)
        sizes = np.linspace(len(basis_idx), budget, self.n_rounds + 1).round().astype(int)[1:]
        n_passes = self.n_rounds + self.n_refine + 1
        for r in range(n_passes):
            t0 = time.perf_counter()
            final = r == n_passes - 1
            basis = RBFBasis(Z, self.gamma_)
            bar.step(f"pass {r + 1}/{n_passes}, {basis.size} basis vectors")
            margin, w_idx, w_margin, n_w, p = self._scan(
                X, ybin, std, basis, beta, bias, cache, n_jobs, rng, f"pass {r + 1}", bar
            )
            t_scan = time.perf_counter() - t0
            rec = {
                "round": r + 1,
                "n_basis": basis.size,
                "n_working": n_w,
                "sample_fraction": p,
                "n_violators": int(np.count_nonzero(margin < 1.0)),
                "n_errors": int(np.count_nonzero(margin <= 0.0)),
                "scan_s": t_scan,
            }
            if final:
                self.history_.append(rec)
                self._log(rec)
                break
            # greedy additions from the violators of the working set
            if r < self.n_rounds and sizes[r] > len(basis_idx):
                new = _draw_violators(
                    w_idx, w_margin, int(sizes[r]) - len(basis_idx), set(basis_idx), rng
                )
                if new.size:
                    Znew = std.transform(X[new])
                    B0 = len(basis_idx)
                    nb = RBFBasis(Znew, self.gamma_)
                    for sl in chunk_slices(n_w, self.chunk_rows):
                        xw = std.transform(X[w_idx[sl]])
                        nb.block(xw, out=cache[sl, B0 : B0 + new.size])
                    Kx = kernel_exact(Znew, Z, self.gamma_)
                    Kbb = np.block([[Kbb, Kx.T], [Kx, kernel_exact(Znew, Znew, self.gamma_)]])
                    Z = np.vstack([Z, Znew])
                    basis_idx = np.concatenate([basis_idx, new])
                    beta = np.concatenate([beta, np.zeros(new.size)])
            t1 = time.perf_counter()
            bar.step(f"Newton {r + 1}/{n_passes - 1}, {len(basis_idx)} basis vectors")
            res = solve_newton(
                cache[:n_w, : len(basis_idx)],
                ybin[w_idx],
                Kbb,
                float(self.C) / p,
                beta,
                bias,
                max_iter=self.max_newton,
                tol=self.tol,
                n_jobs=n_jobs,
                hessian_rows=self.hessian_rows,
                seed=int(rng.randint(2**31)),
            )
            beta, bias = res.beta, res.bias
            rec.update(
                n_basis=len(basis_idx),
                objective_working=res.objective,
                newton_iter=res.n_iter,
                newton_s=time.perf_counter() - t1,
            )
            self.history_.append(rec)
            self._log(rec)

        self.basis_vectors_ = Z.astype(np.float64)
        self.coef_ = beta
        self.intercept_ = float(bias)
        self.n_basis_ = int(Z.shape[0])
        self.basis_index_ = basis_idx
        self.train_accuracy_ = float(np.mean(margin > 0.0))
        return self

    def _log(self, rec: dict) -> None:
        if self.verbose >= 2:
            parts = [f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in rec.items()]
            tqdm.write("  ".join(parts), file=sys.stderr)

    def _initial_basis(self, X, ybin, std: Standardizer, budget: int, rng):
        """Support vectors of an SVC on a subsample, and β, b from Newton on that subsample."""
        n = X.shape[0]
        m = min(self.n_init, n)
        sub = np.sort(rng.choice(n, m, replace=False)) if m < n else np.arange(n)
        for cls in (-1.0, 1.0):  # both classes must be in the subsample
            if not np.any(ybin[sub] == cls):
                sub = np.union1d(sub, np.flatnonzero(ybin == cls)[:1])
        Xs = std.transform(X[sub], np.float64)
        t0 = time.perf_counter()
        svc = SVC(C=float(self.C), gamma=self.gamma_, cache_size=500).fit(Xs, ybin[sub])
        alpha = np.abs(svc.dual_coef_[0])
        margin_sv = svc.support_[alpha < float(self.C) * (1 - 1e-6)]
        bounded_sv = svc.support_[alpha >= float(self.C) * (1 - 1e-6)]
        n0 = max(1, min(budget, round(self.init_fraction * budget)))
        pick = rng.permutation(margin_sv)[:n0]
        if pick.size < n0:
            pick = np.concatenate([pick, rng.permutation(bounded_sv)[: n0 - pick.size]])
        pick = np.sort(pick)
        Zs = Xs[pick].astype(np.float32)
        K = RBFBasis(Zs, self.gamma_).block(Xs.astype(np.float32))
        res = solve_newton(
            K,
            ybin[sub],
            kernel_exact(Zs, Zs, self.gamma_),
            float(self.C),
            max_iter=self.max_newton,
            tol=self.tol,
            n_jobs=_effective_jobs(self.n_jobs),
        )
        rec = {
            "round": 0,
            "n_subsample": int(sub.size),
            "svc_support_vectors": int(svc.support_.size),
            "n_basis": int(pick.size),
            "svc_s": time.perf_counter() - t0,
            "newton_iter": res.n_iter,
        }
        self.history_.append(rec)
        self._log(rec)
        return sub[pick], res.beta, res.bias

    def _scan(
        self, X, ybin, std, basis: RBFBasis, beta, bias, cache, n_jobs: int, rng, desc, outer
    ):
        """One pass over X: margins y·h of all points; kernel rows of the working set → cache.

        The working set holds the points with margin < ``margin_keep``. When it does not fit
        in the cache, it is thinned to a uniform random sample: every row is kept with the
        same probability p (halved at each overflow, old rows thinned alike), so the loss over
        the sample, weighted by 1/p, is an unbiased estimate of the loss over the working set.

        Returns:
            margins (N,), working-set indices, their margins, their count, and p.
        """
        n = X.shape[0]
        B = basis.size
        beta32 = beta.astype(np.float32)
        margin = np.empty(n, dtype=np.float32)
        w_idx = np.empty(cache.shape[0], dtype=np.int64)
        w_margin = np.empty(cache.shape[0], dtype=np.float32)
        thr = np.float32(self.margin_keep)
        n_w = 0
        p = 1.0

        def work(sl: slice):
            K = basis.block(std.transform(X[sl]))
            m = (K @ beta32 + np.float32(bias)) * ybin[sl]
            sel = np.flatnonzero(m < thr)
            return sl, m, sel, K[sel]

        # a pass shorter than a second leaves no bar (delay), so small fits show no empty bars
        bar = tqdm(total=n, desc=desc, disable=self.verbose < 2, unit="pt", leave=False, delay=1.0)

        def done(k: int) -> None:
            bar.update(k)
            outer.advance(k)

        for sl, m, sel, rows in map_chunks(work, n, n_jobs, self.chunk_rows, done):
            margin[sl] = m
            if p < 1.0:
                keep = rng.random(sel.size) < p
                sel, rows = sel[keep], rows[keep]
            while n_w + sel.size > cache.shape[0]:
                p *= 0.5
                n_w = _thin(cache, w_idx, w_margin, n_w, rng.random(n_w) < 0.5)
                keep = rng.random(sel.size) < 0.5
                sel, rows = sel[keep], rows[keep]
            k = sel.size
            cache[n_w : n_w + k, :B] = rows
            w_idx[n_w : n_w + k] = sel + sl.start
            w_margin[n_w : n_w + k] = m[sel]
            n_w += k
        bar.close()
        return margin, w_idx[:n_w].copy(), w_margin[:n_w].copy(), n_w, p


def _effective_jobs(n_jobs: int | None) -> int:
    import os

    if n_jobs is None:
        return 1
    if n_jobs < 0:
        return max(1, (os.cpu_count() or 1) + 1 + n_jobs)
    return max(1, n_jobs)


def _draw_violators(w_idx, w_margin, k: int, exclude: set, rng) -> np.ndarray:
    """Up to k distinct points among the violators (margin < 1), drawn ∝ squared hinge loss."""
    cand = np.flatnonzero(w_margin < 1.0)
    if exclude:
        cand = cand[~np.isin(w_idx[cand], np.fromiter(exclude, dtype=np.int64))]
    if cand.size == 0:
        return np.empty(0, dtype=np.int64)
    loss = np.square(1.0 - w_margin[cand].astype(np.float64))
    k = min(k, cand.size)
    pick = rng.choice(cand, size=k, replace=False, p=loss / loss.sum())
    return np.sort(w_idx[pick])


def _thin(cache, w_idx, w_margin, n_w: int, keep: np.ndarray) -> int:
    """Keep the rows ``keep`` (bool, (n_w,)) of the working set, moved down in place (order
    kept, so no copy of the cache is made). Returns the new row count."""
    rows_all = np.flatnonzero(keep)
    for s in range(0, rows_all.size, 4096):
        rows = rows_all[s : s + 4096]
        cache[s : s + rows.size] = cache[rows]
        w_idx[s : s + rows.size] = w_idx[rows]
        w_margin[s : s + rows.size] = w_margin[rows]
    return int(rows_all.size)
