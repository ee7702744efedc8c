"""BudgetedSVC, its kernel blocks and its Newton solver, on small synthetic data."""

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar
from sklearn.svm import SVC
from sklearn.utils.estimator_checks import parametrize_with_checks

from multiarm_sca.learning import BudgetedSVC
from multiarm_sca.learning.kernel import RBFBasis, build_standardizer, kernel_exact
from multiarm_sca.learning.newton import line_search, objective, solve_newton


def _rings(n, rng, noise=0.0):
    """Two classes separated by the circle ‖x‖ = 1 in the first two of 4 coordinates."""
    X = rng.uniform(-1.6, 1.6, (n, 4))
    r = np.hypot(X[:, 0], X[:, 1]) + noise * rng.standard_normal(n)
    return X, np.where(r < 1.0, -1, 1)


@parametrize_with_checks([BudgetedSVC(budget=40, n_init=100, random_state=0)])
def test_sklearn_conventions(estimator, check):
    # no expected failures: every applicable check passes (array-API and pandas checks
    # skip themselves when those libraries are not configured)
    check(estimator)


def test_kernel_block_matches_float64(rng):
    X = rng.standard_normal((300, 7)).astype(np.float32)
    Z = rng.standard_normal((50, 7)).astype(np.float32)
    K = RBFBasis(Z, 0.2).block(X)
    d2 = np.square(X[:, None, :].astype(float) - Z[None].astype(float)).sum(-1)
    assert np.abs(K - np.exp(-0.2 * d2)).max() < 2e-6
    assert np.abs(kernel_exact(X, Z, 0.2) - np.exp(-0.2 * d2)).max() < 1e-12


def test_standardizer_chunked_equals_numpy(rng):
    X = rng.normal(3.0, 2.0, (1000, 5)).astype(np.float32)
    X[:, 2] = 1.5  # constant column keeps scale 1
    s = build_standardizer(X, chunk_rows=128)
    np.testing.assert_allclose(s.mean, X.astype(float).mean(0), rtol=1e-10)
    expected = X.astype(float).std(0)
    expected[2] = 1.0
    np.testing.assert_allclose(s.scale, expected, rtol=1e-8)


def _problem(rng):
    X, y = _rings(800, rng, noise=0.1)
    Z = X[:50]
    return RBFBasis(Z, 0.8).block(X.astype(np.float32)), y.astype(float), kernel_exact(Z, Z, 0.8)


def test_newton_reaches_stationary_point_and_beats_lbfgs(rng):
    K, y, Kbb = _problem(rng)
    C = 2.0
    res = solve_newton(K, y, Kbb, C, tol=0.0, max_iter=50)
    assert res.converged
    K64 = K.astype(float)

    def fun(z):
        f = K64 @ z[:-1] + z[-1]
        a = y * f < 1
        g = np.r_[Kbb @ z[:-1] + 2 * C * K64[a].T @ (f[a] - y[a]), 2 * C * (f[a] - y[a]).sum()]
        loss = np.maximum(0, 1 - y * f)
        return 0.5 * z[:-1] @ Kbb @ z[:-1] + C * loss @ loss, g

    j, g = fun(np.r_[res.beta, res.bias])
    assert np.linalg.norm(g) < 1e-3 * np.linalg.norm(fun(np.zeros(51))[1])
    ref = minimize(fun, np.zeros(51), jac=True, method="L-BFGS-B", options={"maxiter": 5000})
    assert j <= ref.fun * (1 + 1e-6)
    assert abs(objective(K, y, Kbb, C, res.beta, res.bias) - j) < 1e-5 * j
    assert np.all(np.diff(res.history) <= 1e-9 * abs(res.history[0]))  # monotone descent


def test_line_search_is_exact(rng):
    y = np.where(rng.random(200) < 0.5, -1.0, 1.0)
    f = rng.standard_normal(200)
    df = rng.standard_normal(200)
    a, c, C = -3.0, 2.0, 0.7

    def phi(t):
        loss = np.maximum(0, 1 - y * (f + t * df))
        return a * t + 0.5 * c * t * t + C * loss @ loss

    t = line_search(y, f, df, (a, c), C)
    ref = minimize_scalar(phi, bounds=(0, 50), method="bounded", options={"xatol": 1e-10})
    assert abs(t - ref.x) < 1e-6


def test_budget_accuracy_and_decision_formula(rng):
    X, y = _rings(6000, rng)
    Xt, yt = _rings(3000, rng)
    m = BudgetedSVC(budget=60, gamma=0.1, C=10.0, n_init=1000, random_state=0).fit(X, y)
    assert m.n_basis_ <= 60
    # 60 basis vectors do as well as libSVM with ~600 support vectors on the same data
    svc = SVC(gamma=0.1, C=10.0).fit((X - m.mean_) / m.scale_, y)
    assert svc.n_support_.sum() > 400
    assert m.score(Xt, yt) > 0.98
    assert m.score(Xt, yt) >= svc.score((Xt - m.mean_) / m.scale_, yt) - 0.005
    xs = (Xt[:5] - m.mean_) / m.scale_
    d2 = np.square(xs[:, None, :] - m.basis_vectors_[None]).sum(-1)
    h = np.exp(-m.gamma_ * d2) @ m.coef_ + m.intercept_
    np.testing.assert_allclose(m.decision_function(Xt[:5]), h, rtol=1e-12, atol=1e-12)
    # the basis vectors are training points (scaled)
    np.testing.assert_allclose(
        m.basis_vectors_, (X[m.basis_index_] - m.mean_) / m.scale_, rtol=1e-6, atol=1e-6
    )


def test_small_cache_samples_the_working_set(rng):
    X, y = _rings(6000, rng, noise=0.05)
    kw = {"budget": 40, "gamma": 0.1, "C": 5.0, "n_init": 800, "random_state": 1}
    full = BudgetedSVC(**kw).fit(X, y)
    # room for 1000 rows of 40 floats: the working set overflows and is thinned at random
    small = BudgetedSVC(cache_size=1000 * 40 * 4 / 1e6, **kw).fit(X, y)
    rounds = [r for r in small.history_ if "n_working" in r]
    assert all(r["n_working"] <= 1000 for r in rounds)
    assert min(r["sample_fraction"] for r in rounds) < 1.0
    assert min(r["n_working"] for r in full.history_ if "n_working" in r) > 1500
    assert abs(full.score(X, y) - small.score(X, y)) < 0.02


def test_threads_give_the_same_model(rng):
    X, y = _rings(3000, rng)
    kw = {"budget": 30, "gamma": 1.0, "C": 5.0, "n_init": 500, "random_state": 2}
    a = BudgetedSVC(n_jobs=1, chunk_rows=256, **kw).fit(X, y)
    b = BudgetedSVC(n_jobs=2, chunk_rows=256, **kw).fit(X, y)
    np.testing.assert_array_equal(a.basis_index_, b.basis_index_)
    np.testing.assert_allclose(a.coef_, b.coef_, rtol=1e-4, atol=1e-4)


def test_one_class_is_rejected(rng):
    X = rng.standard_normal((50, 3))
    with pytest.raises(ValueError, match="binary"):
        BudgetedSVC().fit(X, np.ones(50))
