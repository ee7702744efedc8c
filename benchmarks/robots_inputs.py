"""Which transform of the model input ψ a scene's boundary needs: the same budgeted SVM and
calibration as ``multiarm-sca train`` on other columns of ψ. The model file and the runtime
read ``proximities`` (exp(−d/λ), λ = 0.1 m: ``train``'s default), ``points+distances`` and
``points``; the other transforms are experiments.

Usage::

    multiarm-sca pipeline --scene examples/scenes/baxter-arms.toml --preset quick \\
        --out runs/baxter-arms
    .venv/bin/python benchmarks/robots_inputs.py examples/scenes/baxter-arms.toml \\
        runs/baxter-arms/datasets points+distances proximities log-distances inverse-distances

``proximities:λ`` takes another length λ [m] (``proximities:0.05``). DIR holds ``train.zarr``,
``test-balanced.zarr`` and ``test-uniform.zarr`` of a two-arm scene.
For each input: the training accuracy, then accuracy, missed-collision and false-alarm rates on
the balanced and on the uniform test set after the calibration (budget 1000, seed 0, the
default γ = 2.16 / n_inputs and C).
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable

import numpy as np

from multiarm_sca.learning.data import DataRequest, load_pair_data
from multiarm_sca.learning.metrics import classification_metrics
from multiarm_sca.learning.workflow import train_pair_model
from multiarm_sca.scene import load_scene
from multiarm_sca.scene.distances import DEFAULT_PROXIMITY_LENGTH

#: smallest distance [m] the logarithm reads
FLOOR = 1e-3


def variants(n_coords: int) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """ψ transforms of X = [key points (n_coords columns) ; distances]."""

    def log(D: np.ndarray) -> np.ndarray:
        return np.log(np.maximum(D, FLOOR))

    return {
        "points+distances": lambda X: X,
        "proximities": lambda X: np.exp(X[:, n_coords:] / -DEFAULT_PROXIMITY_LENGTH),
        "distances": lambda X: X[:, n_coords:],
        "log-distances": lambda X: log(X[:, n_coords:]),
        "inverse-distances": lambda X: 1.0 / np.maximum(X[:, n_coords:], 10 * FLOOR),
        "points+log-distances": lambda X: np.hstack([X[:, :n_coords], log(X[:, n_coords:])]),
    }


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__)
        return 2
    scene = load_scene(argv[0])
    folder = argv[1]
    request = DataRequest(columns="points+distances")
    train = load_pair_data(f"{folder}/train.zarr", scene=scene, request=request)
    tests = {
        k: load_pair_data(f"{folder}/test-{k}.zarr", scene=scene, request=request)
        for k in ("balanced", "uniform")
    }
    n_coords = train.X.shape[1] - len(train.distance_pairs)
    table = variants(n_coords)
    for v in argv[2:]:  # proximities:λ, another length [m]
        name, _, length = v.partition(":")
        if name == "proximities" and length:
            table[v] = lambda X, lam=float(length): np.exp(X[:, n_coords:] / -lam)
    unknown = [v for v in argv[2:] if v not in table]
    if unknown:
        print(f"error: unknown input {unknown[0]!r} (known: {', '.join(table)})", file=sys.stderr)
        return 2
    print("| input | ψ inputs | training accuracy | balanced test: accuracy / missed / false alarm "
          "| uniform test: accuracy / missed / false alarm |")  # fmt: skip
    print("|---|---|---|---|---|")
    for name in argv[2:]:
        f = table[name]
        X = f(train.X).astype(np.float32)
        outcome = train_pair_model(dataclasses.replace(train, X=X), budget=1000, seed=0)
        cells = []
        for t in tests.values():
            h = outcome.estimator.decision_function(f(t.X).astype(np.float32))
            m = classification_metrics(t.y, h, outcome.offset)
            cells.append(
                f"{m['accuracy']:.4f} / {m['missed_collision_rate']:.4f} / "
                f"{m['false_alarm_rate']:.4f}"
            )
        acc = outcome.estimator.train_accuracy_
        print(f"| {name} | {X.shape[1]} | {acc:.4f} | {cells[0]} | {cells[1]} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
