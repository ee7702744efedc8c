"""Primal Newton solver of the budgeted squared-hinge SVM on a cached kernel block.

With the kernel rows ``K`` (n×B) of the working points against the basis, labels
``y ∈ {−1, +1}``, ``f = K β + b`` and the basis Gram matrix ``K_BB``, it minimises

    J(β, b) = ½ βᵀ K_BB β + C Σ_i max(0, 1 − y_i f_i)²

(Keerthi, Chapelle & DeCoste 2006, "Building SVMs with reduced classifier complexity").
On the active set ``A = {i : y_i f_i < 1}`` J is quadratic, so each Newton step solves

    [K_BB + 2C K_Aᵀ K_A   2C K_Aᵀ1 ] [Δβ]     [K_BB β + 2C K_Aᵀ (f_A − y_A)]
    [2C 1ᵀ K_A            2C |A|   ] [Δb] = − [2C 1ᵀ (f_A − y_A)            ]

followed by an exact line search along (Δβ, Δb) (J is a convex piecewise quadratic in the
step length). The method stops when the active set no longer changes and the full step was
taken, i.e. at the exact minimiser of J.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from multiarm_sca.learning.kernel import map_chunks

#: rows per block when accumulating K_Aᵀ K_A
_HESS_ROWS = 16384


@dataclass
class NewtonResult:
    """Outcome of :func:`solve_newton`.

    Attributes:
        beta: (B,) basis coefficients.
        bias: the bias b.
        objective: J at the solution.
        n_iter: Newton steps taken.
        n_active: points with ``y f < 1`` at the solution.
        converged: the active set was stable and the last step was a full one.
        history: J after each step.
    """

    beta: np.ndarray
    bias: float
    objective: float
    n_iter: int
    n_active: int
    converged: bool
    history: list[float] = field(default_factory=list)


def objective(
    K: np.ndarray, y: np.ndarray, Kbb: np.ndarray, C: float, beta: np.ndarray, bias: float
) -> float:
    """J(β, b) of the module docstring (float64 accumulation)."""
    f = K @ beta.astype(np.float32) + bias
    return _objective_at(f.astype(np.float64), y, Kbb, C, beta)


def _objective_at(
    f: np.ndarray, y: np.ndarray, Kbb: np.ndarray, C: float, beta: np.ndarray
) -> float:
    """J(β, b) from the decision values ``f = Kβ + b`` (float64)."""
    loss = np.maximum(0.0, 1.0 - y * f)
    return float(0.5 * beta @ Kbb @ beta + C * np.dot(loss, loss))


def build_newton_system(
    K: np.ndarray,
    y: np.ndarray,
    Kbb: np.ndarray,
    C: float,
    beta: np.ndarray,
    f: np.ndarray,
    n_jobs: int = 1,
    hessian_rows: int | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hessian H ((B+1)×(B+1)), gradient g (B+1,) and the active mask at (β, f = Kβ + b).

    The gradient is exact. ``K_Aᵀ K_A`` (|A|·B² flops, the dominant cost) is accumulated over
    blocks of active rows (float32 products summed in float64) on ``n_jobs`` threads; when
    |A| > ``hessian_rows`` it is estimated from a uniform sample of that many active rows,
    scaled by |A|/m (sub-sampled Newton: the step stays a descent direction and the exact line
    search on the full objective keeps the method monotone).
    """
    B = Kbb.shape[0]
    active = y * f < 1.0
    idx = np.flatnonzero(active)
    r = (f - y)[idx]
    R = np.stack([np.ones(idx.size), r], axis=1).astype(np.float32)

    def grad_block(sl: slice):
        return K[idx[sl]].T @ R[sl]

    sg = np.zeros((B, 2))
    for part in map_chunks(grad_block, idx.size, n_jobs, _HESS_ROWS):
        sg += part
    hidx, weight = idx, 1.0
    if hessian_rows is not None and idx.size > hessian_rows:
        rng = rng if rng is not None else np.random.default_rng(0)
        hidx = np.sort(rng.choice(idx, hessian_rows, replace=False))
        weight = idx.size / hessian_rows

    def hess_block(sl: slice):
        KA = K[hidx[sl]]
        return KA.T @ KA

    H = np.zeros((B + 1, B + 1))
    for part in map_chunks(hess_block, hidx.size, n_jobs, _HESS_ROWS):
        H[:B, :B] += part
    H[:B, :B] *= 2.0 * C * weight
    H[:B, :B] += Kbb
    H[:B, B] = H[B, :B] = 2.0 * C * sg[:, 0]
    H[B, B] = 2.0 * C * idx.size
    g = np.empty(B + 1)
    g[:B] = Kbb @ beta + 2.0 * C * sg[:, 1]
    g[B] = 2.0 * C * float(r.sum())
    return H, g, active


def _solve_spd(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """−H⁻¹ g by Cholesky with a diagonal jitter.

    H is accumulated from float32 kernel rows, so eigenvalues below ~1e-6·max are round-off
    (on panda-pair data smaller jitters fail); the jitter starts there and grows until the
    factorisation succeeds. The result stays a
    descent direction (H + εI is positive definite) and the line search takes care of the rest.
    """
    n = H.shape[0]
    diag = np.arange(n)
    jitter = 1e-6 * max(1.0, float(np.max(np.diag(H))))
    for _ in range(10):
        Hj = H.copy()
        Hj[diag, diag] += jitter
        try:
            L = np.linalg.cholesky(Hj)
        except np.linalg.LinAlgError:
            jitter *= 10.0
            continue
        u = scipy.linalg.solve_triangular(L, g, lower=True, check_finite=False)
        return -scipy.linalg.solve_triangular(L.T, u, lower=False, check_finite=False)
    return -g / np.maximum(np.diag(H), 1e-12)


def line_search(
    y: np.ndarray,
    f: np.ndarray,
    df: np.ndarray,
    quad: tuple[float, float],
    C: float,
    max_iter: int = 30,
) -> float:
    """Exact minimiser t ≥ 0 of ``φ(t) = a·t + ½ c·t² + C Σ max(0, 1 − y(f + t·df))²``.

    Args:
        quad: ``(a, c)`` = ``(Δβᵀ K_BB β, Δβᵀ K_BB Δβ)``, the regulariser part of φ.

    φ is convex and piecewise quadratic; safeguarded Newton iterations on φ' (bisection when
    a step leaves the bracket) find its root, usually in 2–4 iterations.
    """
    a, c = quad
    f = f.astype(np.float64)
    df = df.astype(np.float64)

    def deriv(t: float) -> tuple[float, float]:
        ft = f + t * df
        act = y * ft < 1.0
        d1 = a + c * t + 2.0 * C * float(np.dot(ft[act] - y[act], df[act]))
        d2 = c + 2.0 * C * float(np.dot(df[act], df[act]))
        return d1, d2

    d1, _ = deriv(0.0)
    if d1 >= 0.0:
        return 0.0
    lo, hi = 0.0, np.inf
    t = 1.0
    for _ in range(max_iter):
        d1, d2 = deriv(t)
        if abs(d1) <= 1e-12 * max(1.0, abs(a)):
            return t
        if d1 < 0.0:
            lo = t
        else:
            hi = t
        t_new = t - d1 / d2 if d2 > 0 else np.inf
        if not (lo < t_new < hi):
            t_new = 0.5 * (lo + hi) if np.isfinite(hi) else 2.0 * max(t, lo)
        if abs(t_new - t) <= 1e-12 * max(1.0, t):
            return t_new
        t = t_new
    return t if np.isfinite(t) else lo


def solve_newton(
    K: np.ndarray,
    y: np.ndarray,
    Kbb: np.ndarray,
    C: float,
    beta0: np.ndarray | None = None,
    bias0: float = 0.0,
    max_iter: int = 30,
    tol: float = 1e-7,
    n_jobs: int = 1,
    hessian_rows: int | None = None,
    seed: int = 0,
) -> NewtonResult:
    """Minimise J(β, b) (module docstring) over the rows of ``K`` by Newton's method.

    Args:
        K: (n, B) float32 kernel rows of the working points against the basis.
        y: (n,) labels in {−1, +1}.
        Kbb: (B, B) float64 Gram matrix of the basis.
        C: weight of the squared hinge loss (> 0).
        beta0, bias0: warm start.
        max_iter: maximum number of Newton steps.
        tol: stop when a step lowers J by less than ``tol·J``.
        n_jobs: threads for the Hessian.
        hessian_rows: estimate ``K_Aᵀ K_A`` from this many active rows at most (None: all).
        seed: seed of that sample.
    """
    y = np.asarray(y, dtype=np.float64)
    rng = np.random.default_rng(seed)
    B = Kbb.shape[0]
    beta = np.zeros(B) if beta0 is None else np.array(beta0, dtype=np.float64)
    bias = float(bias0)
    f = (K @ beta.astype(np.float32)).astype(np.float64) + bias
    history: list[float] = []
    converged = False
    j_prev = np.inf
    n_iter = 0
    while n_iter < max_iter:
        n_iter += 1
        H, g, active = build_newton_system(K, y, Kbb, C, beta, f, n_jobs, hessian_rows, rng)
        step = _solve_spd(H, g)
        dbeta, db = step[:B], float(step[B])
        df = (K @ dbeta.astype(np.float32)).astype(np.float64) + db
        Kd = Kbb @ dbeta
        t = line_search(y, f, df, (float(Kd @ beta), float(Kd @ dbeta)), C)
        beta_new = beta + t * dbeta
        bias_new = bias + t * db
        f_new = (K @ beta_new.astype(np.float32)).astype(np.float64) + bias_new  # no drift
        j = _objective_at(f_new, y, Kbb, C, beta_new)
        if j >= j_prev:  # float32 round-off level reached: keep the previous iterate
            converged = True
            break
        beta, bias, f = beta_new, bias_new, f_new
        history.append(j)
        stable = np.array_equal(y * f < 1.0, active)
        if (stable and abs(t - 1.0) < 1e-9) or j_prev - j <= tol * abs(j):
            converged = True
            break
        j_prev = j
    return NewtonResult(
        beta=beta,
        bias=bias,
        objective=history[-1] if history else np.nan,
        n_iter=n_iter,
        n_active=int(np.count_nonzero(y * f < 1.0)),
        converged=converged,
        history=history,
    )
