"""Hyper-parameter search over (γ, C) on a subsample, in parallel processes (joblib).

Each grid point fits a :class:`~multiarm_sca.learning.BudgetedSVC` with the target budget on
``n_train`` random points and scores it on ``n_val`` other points (accuracy; missed-collision
and false-alarm rates at offset 0 reported beside).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from multiarm_sca.learning.budgeted_svc import BudgetedSVC
from multiarm_sca.learning.errors import TrainingDataError
from multiarm_sca.learning.metrics import classification_metrics

#: default grid; γ is in the standardised feature space (1/d ≈ 0.028 for 36 features)
DEFAULT_GAMMAS = (0.01, 0.02, 0.04, 0.08)
DEFAULT_CS = (1.0, 10.0, 100.0)


@dataclass
class SearchResult:
    """``best``: the row with the highest validation accuracy; ``results``: all rows (dicts
    with gamma, C, accuracy, missed_collision_rate, false_alarm_rate, n_basis, fit_s)."""

    best: dict
    results: list[dict]


def _score(Xtr, ytr, Xva, yva, gamma, C, budget, seed, kwargs) -> dict:
    t0 = time.perf_counter()
    est = BudgetedSVC(budget=budget, gamma=gamma, C=C, random_state=seed, **kwargs).fit(Xtr, ytr)
    m = classification_metrics(yva, est.decision_function(Xva))
    return {
        "gamma": float(gamma),
        "C": float(C),
        "accuracy": m["accuracy"],
        "missed_collision_rate": m["missed_collision_rate"],
        "false_alarm_rate": m["false_alarm_rate"],
        "n_basis": est.n_basis_,
        "fit_s": time.perf_counter() - t0,
    }


def search_hyperparameters(
    X: np.ndarray,
    y: np.ndarray,
    budget: int,
    gammas: Sequence[float] = DEFAULT_GAMMAS,
    Cs: Sequence[float] = DEFAULT_CS,
    n_train: int = 20000,
    n_val: int = 20000,
    n_jobs: int = 2,
    seed: int = 0,
    verbose: int = 0,
    **estimator_kwargs,
) -> SearchResult:
    """Grid search of (γ, C); see the module docstring. ``verbose`` ≥ 1: a progress bar on
    stderr counts the fitted grid points.

    Raises:
        TrainingDataError: fewer than 2 rows per split.
    """
    from joblib import Parallel, delayed

    from multiarm_sca.progress import Progress

    n = X.shape[0]
    n_train = min(n_train, n // 2)
    n_val = min(n_val, n - n_train)
    if n_train < 2 or n_val < 2:
        raise TrainingDataError(f"{n} rows are too few for a hyper-parameter search")
    perm = np.random.default_rng(seed).permutation(n)
    tr, va = np.sort(perm[:n_train]), np.sort(perm[n_train : n_train + n_val])
    Xtr, ytr, Xva, yva = X[tr], y[tr], X[va], y[va]
    kwargs = {"n_init": min(10000, n_train), "n_jobs": 1, **estimator_kwargs}
    grid = list(itertools.product(gammas, Cs))
    bar = Progress(len(grid), "search γ, C", unit="fit", enabled=verbose >= 1)
    rows = []
    try:
        for row in Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
            delayed(_score)(Xtr, ytr, Xva, yva, g, c, budget, seed, kwargs) for g, c in grid
        ):
            rows.append(row)
            bar.step(f"gamma {row['gamma']:g} C {row['C']:g}: accuracy {row['accuracy']:.4f}")
            bar.advance()
    finally:
        bar.close()
    key = lambda r: (-r["accuracy"], r["missed_collision_rate"], r["gamma"], r["C"])  # noqa: E731
    rows = sorted(rows, key=key)
    return SearchResult(best=rows[0], results=rows)
