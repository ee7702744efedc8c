"""Where the accuracy of a learned clearance model comes from: its calibrated d̂, the raw
minimum before the calibration, and its geometric term alone (the residuals set to zero),
against the exact clearance of each dataset.

    .venv/bin/python benchmarks/clearance_accuracy.py --model models/clr-paper.npz \
        --dataset datasets/clr-test-ns.zarr --dataset datasets/clr-test-uniform.zarr

Errors in mm: near = true clearance 0–50 mm, all = every row (both clipped at the model's
cap); near max: the largest near error, near over: the largest overestimate (predicted −
true) near the surface; missed = in contact among those predicted at or above the model's
margin.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from multiarm_sca.learning.clearance import NEAR_BAND, clearance_metrics
from multiarm_sca.runtime.clearance import ClearanceModel, load_clearance_model
from multiarm_sca.sampling import open_dataset
from multiarm_sca.scene import load_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--dataset", action="append", required=True)
    parser.add_argument("--max-points", type=int)
    args = parser.parse_args()
    scene = load_scene("panda-pair")
    model = load_clearance_model(args.model, scene)
    mf = model.model_file
    geometry = ClearanceModel(
        scene,
        type(mf)(
            **{
                **mf.__dict__,
                "weights": np.zeros_like(mf.weights),
                "residual_bounds": np.zeros_like(mf.residual_bounds),
            }
        ),
    )
    print(
        f"{Path(args.model).name}: geometry {mf.geometry}, offset at the margin "
        f"{1e3 * model.offset:.2f} mm, margin {1e3 * model.margin:.1f} mm"
    )
    head = (
        f"{'dataset':<24} {'d̂':<14} {'near n':>7} {'near MAE':>9} {'near p99':>9} "
        f"{'near max':>9} {'near over':>9} {'all MAE':>8} {'all p99':>8} {'missed':>8} {'of':>6}"
    )
    print(head)
    print("-" * len(head))
    for path in args.dataset:
        ds = open_dataset(path)
        ds.check_scene(scene)
        n = ds.n if args.max_points is None else min(ds.n, args.max_points)
        Q = np.asarray(ds.q[:n], dtype=float)
        true = np.minimum(np.asarray(ds.clearance[:n], dtype=float), model.cap)  # type: ignore[index]
        near = (true >= NEAR_BAND[0]) & (true <= NEAR_BAND[1])
        for name, pred in (
            ("calibrated", model.clearance_batch(Q)),
            ("raw", model.clearance_batch(Q, calibrated=False)),
            ("geometry only", geometry.clearance_batch(Q, calibrated=False)),
        ):
            m = clearance_metrics(pred, true, model.margin)
            worst = float(np.abs(pred - true)[near].max()) * 1e3 if near.any() else float("nan")
            over = float((pred - true)[near].max()) * 1e3 if near.any() else float("nan")
            print(
                f"{Path(path).name:<24} {name:<14} {m['n_near']:>7} "
                f"{m['near_clearance_mae_mm']:>9.3f} {m['near_clearance_p99_mm']:>9.3f} "
                f"{worst:>9.2f} {over:>9.2f} {m['clearance_mae_mm']:>8.3f} "
                f"{m['clearance_p99_mm']:>8.3f} "
                f"{m['missed_at_margin']:>8.5f} {m['n_at_margin']:>6}"
            )


if __name__ == "__main__":
    main()
