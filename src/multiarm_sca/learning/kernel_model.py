"""The decision function shared by the fitted kernel classifiers (budgeted and baseline):

h(φ) = Σ_j coef_j exp(−γ ‖(φ − mean)/scale − z_j‖²) + b      (float64)
"""

from __future__ import annotations

import numpy as np
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from multiarm_sca.learning.kernel import Standardizer, build_standardizer, decision_exact


class KernelExpansionMixin:
    """``decision_function`` / ``predict`` from ``mean_``, ``scale_``, ``gamma_``,
    ``basis_vectors_``, ``coef_``, ``intercept_`` and ``classes_``."""

    def _prepare_fit(self, X, y) -> tuple[np.ndarray, np.ndarray, np.ndarray, Standardizer]:
        """Validate parameters and binary data; set ``classes_``, ``mean_``, ``scale_`` and
        ``gamma_`` (``"scale"``: 1/d). Returns X, y, the class index of each row and the
        standardisation."""
        self._validate_params()  # type: ignore[attr-defined]
        X, y = validate_data(self, X, y, dtype=[np.float32, np.float64], order="C")
        check_classification_targets(y)
        self.classes_, y_idx = np.unique(y, return_inverse=True)
        if self.classes_.size != 2:
            raise ValueError(
                "Only binary classification is supported. "
                f"{type(self).__name__} got {self.classes_.size} class(es)."
            )
        std = build_standardizer(X)
        self.mean_, self.scale_ = std.mean, std.scale
        gamma = self.gamma  # type: ignore[attr-defined]
        self.gamma_ = 1.0 / X.shape[1] if gamma == "scale" else float(gamma)
        return X, y, y_idx, std

    def decision_function(self, X) -> np.ndarray:
        """h of the module docstring for raw features X (N, d); > 0 means ``classes_[1]``."""
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=[np.float64, np.float32])
        Xs = (np.asarray(X, dtype=np.float64) - self.mean_) / self.scale_  # type: ignore[attr-defined]
        return decision_exact(
            Xs,
            self.basis_vectors_,  # type: ignore[attr-defined]
            self.coef_,  # type: ignore[attr-defined]
            self.gamma_,  # type: ignore[attr-defined]
            self.intercept_,  # type: ignore[attr-defined]
        )

    def predict(self, X) -> np.ndarray:
        """``classes_[1]`` where h > 0, else ``classes_[0]``."""
        h = self.decision_function(X)
        return self.classes_[(h > 0).astype(int)]  # type: ignore[attr-defined]
