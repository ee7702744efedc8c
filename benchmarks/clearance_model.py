"""Evaluation time of the learned clearance d̂ + ∇d̂ against the classifier's Γ + ∇Γ, in one
run, on the same near-surface configurations, interleaved in blocks (the host's speed
drifts): each model on its compiled path (if built) and on numpy.

    .venv/bin/python benchmarks/clearance_model.py --model models/clr-paper.npz \
        --dataset datasets/clr-test-ns.zarr [--gamma-model models/m.npz] [--n 2000]

Without --gamma-model, Γ is a synthetic 3000-vector model on ψ = key points + distances
(its cost depends only on its sizes). Times are from q: the joint-limit check, Pinocchio's
kinematics (with the joint Jacobians) and the model.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np

from multiarm_sca.bench.models import synthetic_model
from multiarm_sca.runtime import GammaModel, load_model
from multiarm_sca.runtime.clearance import ClearanceModel, load_clearance_model
from multiarm_sca.sampling import open_dataset
from multiarm_sca.scene import load_scene


def _block(fn: Callable[[np.ndarray], object], Q: np.ndarray) -> np.ndarray:
    out = np.empty(len(Q))
    for k, q in enumerate(Q):
        t0 = time.perf_counter()
        fn(q)
        out[k] = time.perf_counter() - t0
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--gamma-model")
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--blocks", type=int, default=5)
    args = parser.parse_args()
    scene = load_scene("panda-pair")
    mf = load_clearance_model(args.model, scene).model_file
    gam = (
        load_model(args.gamma_model, scene)
        if args.gamma_model
        else synthetic_model(scene, 3000, distances=True)
    )
    assert isinstance(gam, GammaModel)
    runs: dict[str, Callable[[np.ndarray], object]] = {}
    try:
        clr_c = ClearanceModel(scene, mf, native=True)
        runs[f"d̂ + ∇d̂ compiled ({clr_c.n_pairs} pairs x {clr_c.n_basis} basis)"] = (
            clr_c.clearance_and_grad
        )
    except (ImportError, ValueError) as exc:
        print(f"(no compiled d̂: {exc})")
    clr_n = ClearanceModel(scene, mf, native=False)
    runs["d̂ + ∇d̂ numpy"] = clr_n.clearance_and_grad
    gam_n = GammaModel(scene, gam.model_file, native=False)
    try:
        gam_c = GammaModel(scene, gam.model_file, native=True)
        runs[f"Γ + ∇Γ compiled ({gam.n_support} SVs, {gam.n_features} inputs)"] = (
            gam_c.gamma_and_grad
        )
    except ImportError as exc:
        print(f"(no compiled Γ: {exc})")
    runs["Γ + ∇Γ numpy"] = gam_n.gamma_and_grad
    Q = np.asarray(open_dataset(args.dataset).q[: args.n], dtype=float)
    for fn in runs.values():
        for q in Q[:50]:
            fn(q)
    times: dict[str, list[np.ndarray]] = {name: [] for name in runs}
    for _ in range(args.blocks):
        for name, fn in runs.items():
            times[name].append(_block(fn, Q))
    print(
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; {len(Q)} configurations x "
        f"{args.blocks} blocks, interleaved"
    )
    med = {name: float(np.median(np.concatenate(t))) * 1e6 for name, t in times.items()}
    p99 = {name: float(np.percentile(np.concatenate(t), 99)) * 1e6 for name, t in times.items()}
    ref = next((n for n in runs if n.startswith("Γ + ∇Γ compiled")), "Γ + ∇Γ numpy")
    print(f"{'evaluation':<54} {'median [us]':>11} {'p99 [us]':>9} {'x ' + ref[:12]:>16}")
    for name in runs:
        print(f"{name:<54} {med[name]:>11.1f} {p99[name]:>9.1f} {med[name] / med[ref]:>16.2f}")


if __name__ == "__main__":
    main()
