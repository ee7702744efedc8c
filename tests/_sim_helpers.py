"""Helpers of the closed-loop tests: a small Γ model trained in the test from a few thousand
exactly labelled configurations."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multiarm_sca.learning import BudgetedSVC
from multiarm_sca.runtime import ModelFile, save_model
from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.sampling.balanced import BalancedSampler
from multiarm_sca.scene import Scene


def train_small_model(scene: Scene, path: Path, n: int = 4000, budget: int = 300, seed: int = 0):
    """Balanced sample of ``n`` labelled configurations, a BudgetedSVC of ``budget`` basis
    vectors on φ(q), written as a model file at ``path``. Returns the path."""
    rng = np.random.default_rng(seed)
    chunk = BalancedSampler().sample_chunk(scene, CollisionLabeller(scene), rng, n)
    X = scene.features(chunk.q.astype(float))
    svc = BudgetedSVC(budget=budget, C=10.0, n_init=n, random_state=seed).fit(X, chunk.label)
    assert list(svc.classes_) == [-1, 1]  # decision > 0: free
    mf = ModelFile(
        support_vectors=np.asarray(svc.basis_vectors_, dtype=float),
        coef=np.asarray(svc.coef_, dtype=float),
        rbf_gamma=float(svc.gamma_),
        bias=float(svc.intercept_),
        offset=0.0,
        feature_mean=np.asarray(svc.mean_, dtype=float),
        feature_scale=np.asarray(svc.scale_, dtype=float),
        feature_columns=np.arange(scene.n_features),
        arms=(scene.arms[0].name, scene.arms[1].name),
        scene_fingerprint=scene.fingerprint,
        metadata={"scene": scene.name, "feature_spec": scene.feature_spec()},
    )
    return save_model(path, mf)
