"""Helpers of the closed-loop tests: a small Γ model trained in the test from a few thousand
exactly labelled configurations."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multiarm_sca.learning import BudgetedSVC
from multiarm_sca.learning.export import export_model
from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.sampling.balanced import BalancedSampler
from multiarm_sca.scene import Scene


def train_small_model(scene: Scene, path: Path, n: int = 4000, budget: int = 300, seed: int = 0):
    """Balanced sample of ``n`` labelled configurations, a BudgetedSVC of ``budget`` basis
    vectors on φ(q) (uncalibrated), written as a model file at ``path``. Returns the path."""
    rng = np.random.default_rng(seed)
    chunk = BalancedSampler().sample_chunk(scene, CollisionLabeller(scene), rng, n)
    X = scene.features(chunk.q.astype(float))
    svc = BudgetedSVC(budget=budget, C=10.0, n_init=n, random_state=seed).fit(X, chunk.label)
    arms = (scene.arms[0].name, scene.arms[1].name)
    return export_model(path, svc, scene, arms)
