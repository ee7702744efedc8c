"""The model input ψ of one arm pair, the one map used for training and at run time.

A boundary model of arms (a, b) reads the key points of its two arms, ``φ_c = φ(q)[columns]``,
and, if its ``distance_pairs`` are not empty, appends the distances between the listed points
(:mod:`multiarm_sca.scene.distances`)::

    ψ(φ) = [φ_c ; d_1 … d_k]

or, with a proximity length λ > 0, the proximities of those pairs alone,
``ψ(φ) = [exp(−d_1/λ) … exp(−d_k/λ)]``.

:meth:`ModelInput.batch` maps many rows (datasets, batches), :meth:`ModelInput.value` and
:meth:`ModelInput.pullback` one vector at a time with preallocated buffers (the control loop).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from multiarm_sca.scene.distances import (
    DistanceMap,
    no_pairs,
    with_distances,
    with_proximities,
)

if TYPE_CHECKING:
    from multiarm_sca.scene.scene import Scene


class ModelInput:
    """ψ of one arm pair.

    Args:
        columns: (n_in,) columns of the scene's φ that ψ starts with.
        distance_pairs: (k, 2) point pairs of those columns whose distances follow them.
        n_scene_features: length of the scene's φ.
        proximity_length: λ [m] > 0: ψ is the proximities ``exp(−d/λ)`` of the pairs alone
            (the pairs must not be empty); 0: the key points, then the distances.
    """

    def __init__(
        self,
        columns: np.ndarray,
        distance_pairs: np.ndarray,
        n_scene_features: int,
        proximity_length: float = 0.0,
    ):
        self.columns = np.asarray(columns, dtype=np.intp)
        self.distance_pairs = np.asarray(distance_pairs, dtype=np.intp).reshape(-1, 2)
        self.proximity_length = float(proximity_length)
        if self.proximity_length > 0.0 and not len(self.distance_pairs):
            raise ValueError("a proximity input needs at least one distance pair")
        self.n_in = len(self.columns)
        #: where the distance part starts in ψ (0: ψ holds no coordinates)
        self.head = 0 if self.proximity_length > 0.0 else self.n_in
        self.n_features = self.head + len(self.distance_pairs)
        self.all_columns = bool(
            self.n_in == n_scene_features and np.array_equal(self.columns, np.arange(self.n_in))
        )
        self._dist = (
            DistanceMap(self.distance_pairs, self.n_in, self.proximity_length)
            if len(self.distance_pairs)
            else None
        )
        self._psi = np.empty(self.n_features)
        self._psi_dist = self._psi[self.head :]
        #: ∂h/∂ψ is written here by the caller before :meth:`pullback`
        self.grad = np.empty(self.n_features)
        self._grad_dist = self.grad[self.head :]
        # ∂h/∂φ_c: the head of grad when ψ starts with φ_c, else a buffer of its own
        self._grad_points = self.grad[: self.n_in] if self.head else np.empty(self.n_in)

    @classmethod
    def for_arms(
        cls,
        scene: Scene,
        arms: Sequence[int | str],
        distances: bool,
        proximity_length: float = 0.0,
    ) -> ModelInput:
        """ψ of two arms of ``scene``: their key points, then (with ``distances``) the distances
        between every key point of one and every key point of the other; with
        ``proximity_length`` > 0 the proximities of those pairs instead of both."""
        arms = list(arms)
        pairs = scene.distance_pairs(arms) if distances or proximity_length > 0 else no_pairs()
        return cls(scene.feature_columns(arms), pairs, scene.n_features, proximity_length)

    # ------------------------------------------------------------------ batches
    def batch(self, F: np.ndarray, dtype=None) -> np.ndarray:
        """ψ of a batch of scene features F (N, n_scene_features) → (N, n_features), dtype of
        F by default (distances computed in float64)."""
        return self.from_columns(F if self.all_columns else F[:, self.columns], dtype)

    def from_columns(self, Fc: np.ndarray, dtype=None) -> np.ndarray:
        """ψ of a batch already restricted to the columns, Fc (N, n_in) → (N, n_features)."""
        if self._dist is None:
            return Fc if dtype is None else Fc.astype(dtype, copy=False)
        if self.proximity_length > 0.0:
            return with_proximities(Fc, self.distance_pairs, self.proximity_length, dtype)
        return with_distances(Fc, self.distance_pairs, dtype)

    # ------------------------------------------------------------------ one vector
    def value(self, phi: np.ndarray) -> np.ndarray:
        """ψ (n_features,) of one scene feature vector φ: a buffer the next call overwrites
        (or a view of φ itself when ψ is φ)."""
        phi_c = phi if self.all_columns else phi[self.columns]
        if self._dist is None:
            return phi_c
        if self.head:
            self._psi[: self.head] = phi_c
        self._dist.values(phi_c, self._psi_dist)
        return self._psi

    def pullback(self) -> np.ndarray:
        """∂h/∂φ_c (n_in,) from ∂h/∂ψ in :attr:`grad` (n_features,) at the ψ of the last
        :meth:`value` call; computed in place in the head of :attr:`grad` (a view of it), or in
        a buffer of its own for a proximity input."""
        if self._dist is None:
            return self.grad
        if not self.head:
            self._grad_points[:] = 0.0
        return self._dist.pullback(self._grad_dist, self._grad_points)

    def restrict(self, jac: np.ndarray) -> np.ndarray:
        """The rows of a scene feature Jacobian (n_scene_features, n) that φ_c reads."""
        return jac if self.all_columns else jac[self.columns]
