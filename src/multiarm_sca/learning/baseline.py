"""The baseline: scikit-learn's :class:`~sklearn.svm.SVC` (libSVM) on a random subsample,
on the same standardised features and with the same decision-function form as
:class:`~multiarm_sca.learning.BudgetedSVC`, so it can be evaluated and exported alike."""

from __future__ import annotations

import time
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.svm import SVC
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions

from multiarm_sca.learning.kernel_model import KernelExpansionMixin


class SubsampleSVC(KernelExpansionMixin, ClassifierMixin, BaseEstimator):
    """libSVM RBF SVC fitted on at most ``max_samples`` random training points.

    Parameters:
        max_samples: subsample size (libSVM time grows roughly quadratically with it).
        gamma: RBF γ in the standardised feature space, or ``"scale"`` (1/d).
        C: hinge-loss weight of libSVM.
        cache_size: libSVM kernel cache [MB].
        random_state: seed of the subsample.

    Attributes (same as BudgetedSVC): ``classes_``, ``mean_``, ``scale_``, ``gamma_``,
    ``basis_vectors_`` (the support vectors, scaled), ``coef_`` (signed dual coefficients),
    ``intercept_``, ``n_basis_``, ``fit_seconds_``.
    """

    _parameter_constraints: dict = {  # noqa: RUF012 (scikit-learn convention)
        "max_samples": [Interval(Integral, 2, None, closed="left")],
        "gamma": [StrOptions({"scale"}), Interval(Real, 0, None, closed="neither")],
        "C": [Interval(Real, 0, None, closed="neither")],
        "cache_size": [Interval(Real, 0, None, closed="neither")],
        "random_state": ["random_state"],
    }

    def __init__(
        self,
        max_samples: int = 20000,
        gamma: float | str = "scale",
        C: float = 1.0,
        cache_size: float = 1000.0,
        random_state=None,
    ):
        self.max_samples = max_samples
        self.gamma = gamma
        self.C = C
        self.cache_size = cache_size
        self.random_state = random_state

    def fit(self, X, y):
        """Fit libSVM on a random subsample of (X, y)."""
        X, y, _, std = self._prepare_fit(X, y)
        n = X.shape[0]
        rng = check_random_state(self.random_state)
        idx = (
            np.sort(rng.choice(n, self.max_samples, replace=False))
            if n > self.max_samples
            else (np.arange(n))
        )
        t0 = time.perf_counter()
        svc = SVC(C=float(self.C), gamma=self.gamma_, cache_size=float(self.cache_size))
        svc.fit(std.transform(X[idx], np.float64), y[idx])
        self.fit_seconds_ = time.perf_counter() - t0
        # SVC.decision_function = dual_coef_ · K + intercept_, positive for classes_[1]
        self.classes_ = svc.classes_
        self.basis_vectors_ = np.asarray(svc.support_vectors_, dtype=np.float64)
        self.coef_ = np.asarray(svc.dual_coef_[0], dtype=np.float64)
        self.intercept_ = float(svc.intercept_[0])
        self.n_basis_ = int(self.coef_.size)
        self.n_train_ = int(idx.size)
        return self
