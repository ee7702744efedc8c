"""The decision function shared by the fitted kernel classifiers (budgeted and baseline):

h(φ) = Σ_j coef_j exp(−γ ‖(φ − mean)/scale − z_j‖²) + b      (float64)
"""

from __future__ import annotations

import numpy as np
from sklearn.utils.validation import check_is_fitted, validate_data

from multiarm_sca.learning.kernel import decision_exact


class KernelExpansionMixin:
    """``decision_function`` / ``predict`` from ``mean_``, ``scale_``, ``gamma_``,
    ``basis_vectors_``, ``coef_``, ``intercept_`` and ``classes_``."""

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
