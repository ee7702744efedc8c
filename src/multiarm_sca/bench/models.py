"""Synthetic models of an exact size, for timing (not collision models)."""

from __future__ import annotations

import numpy as np

from multiarm_sca.runtime import GammaModel
from multiarm_sca.scene.inputs import ModelInput


def synthetic_model(scene, n_sv: int, seed: int = 0, distances: bool = False):
    """A Γ model of ``n_sv`` support vectors for the first two arms: the scaled inputs of
    random configurations, random signed coefficients (timing only, not a collision model);
    with ``distances`` the input ψ appends the inter-arm key-point distances."""
    rng = np.random.default_rng(seed)
    arms = [scene.arms[0].name, scene.arms[1].name]
    Q = rng.uniform(scene.lower, scene.upper, size=(max(n_sv, 500), scene.n_active))
    F = ModelInput.for_arms(scene, arms, distances).batch(scene.features(Q))
    mean, scale = F.mean(axis=0), F.std(axis=0)
    X = (F[:n_sv] - mean) / scale
    gamma = 1.0 / F.shape[1]
    return GammaModel.from_arrays(
        scene, X, rng.normal(size=n_sv) * (8.0 / np.sqrt(n_sv)), gamma, bias=1.5,
        feature_mean=mean, feature_scale=scale, distances=distances,
    )  # fmt: skip
