"""Evaluation time of the learned clearance d̂ + ∇d̂ against the classifier's Γ + ∇Γ, in one
run, on the same near-surface configurations, interleaved in blocks (the host's speed
drifts).

    .venv/bin/python benchmarks/clearance_model.py --model models/clr-paper.npz \
        --dataset datasets/clr-test-ns.zarr [--gamma-model models/m.npz] [--n 2000]

Without --gamma-model, Γ is a synthetic 3000-vector model on ψ = key points + distances
(its cost depends only on its sizes).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from multiarm_sca.bench.models import synthetic_model
from multiarm_sca.runtime import load_clearance_model, load_model
from multiarm_sca.sampling import open_dataset
from multiarm_sca.scene import load_scene


def _block(fn, Q) -> np.ndarray:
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
    clr = load_clearance_model(args.model, scene)
    gam = (
        load_model(args.gamma_model, scene)
        if args.gamma_model
        else synthetic_model(scene, 3000, distances=True)
    )
    Q = np.asarray(open_dataset(args.dataset).q[: args.n], dtype=float)
    for q in Q[:50]:
        clr.clearance_and_grad(q)
        gam.gamma_and_grad(q)
    tc, tg = [], []
    for _ in range(args.blocks):
        tc.append(_block(clr.clearance_and_grad, Q))
        tg.append(_block(gam.gamma_and_grad, Q))
    c, g = np.concatenate(tc) * 1e6, np.concatenate(tg) * 1e6
    print(
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; {len(Q)} configurations x "
        f"{args.blocks} blocks, interleaved"
    )
    print(f"{'evaluation':<44} {'median [us]':>11} {'p99 [us]':>9}")
    name = f"d̂ + ∇d̂ ({clr.n_pairs} pairs x {clr.n_basis} basis)"
    print(f"{name:<44} {np.median(c):>11.1f} {np.percentile(c, 99):>9.1f}")
    name = f"Γ + ∇Γ ({gam.n_support} SVs, {gam.n_features} inputs, float64)"
    print(f"{name:<44} {np.median(g):>11.1f} {np.percentile(g, 99):>9.1f}")
    print(f"ratio of medians d̂/Γ: {np.median(c) / np.median(g):.2f}")


if __name__ == "__main__":
    main()
