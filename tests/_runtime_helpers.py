"""Helpers of the runtime tests: Γ models built from known arrays."""

from __future__ import annotations

from multiarm_sca.runtime.model_file import ModelFile


def synthetic_model_file(scene, rng, n_sv: int = 50, arms=("left", "right"), **overrides):
    """A valid model file for ``scene``: support vectors are scaled features of random
    configurations, coefficients random with both signs."""
    cols = scene.feature_columns(list(arms))
    Q = rng.uniform(scene.lower, scene.upper, size=(max(n_sv, 20), scene.n_active))
    F = scene.features(Q)[:, cols]
    mean, scale = F.mean(axis=0), F.std(axis=0) + 0.05
    X = (F - mean) / scale
    fields = dict(
        support_vectors=X[:n_sv].copy(),
        coef=rng.normal(size=n_sv),
        rbf_gamma=0.1,
        bias=0.3,
        offset=0.05,
        feature_mean=mean,
        feature_scale=scale,
        feature_columns=cols,
        arms=tuple(arms),
        scene_fingerprint=scene.fingerprint,
        metadata={"scene": scene.name, "feature_spec": scene.feature_spec()},
    )
    fields.update(overrides)
    return ModelFile(**fields)
