"""Clearance-label throughput on panda-pair, side by side, in one run.

Compares a plain loop over ``pin.computeDistances`` (every checked pair, exact meshes, no
broad phase) with :class:`~multiarm_sca.sampling.ClearanceLabeller` (sphere bounds, hull then
mesh distances by branch and bound) in this process and on 2 worker processes (the dataset
machinery: ``make_chunk`` through joblib), on the same configurations, uniform and
near-surface; checks that the labeller equals the plain loop on every free configuration and
agrees with it on contact.

    .venv/bin/python benchmarks/clearance_labels.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from multiarm_sca.sampling import (
    ClearanceLabeller,
    NearSurfaceSampler,
    make_chunk,
    plain_clearance,
)
from multiarm_sca.scene import load_scene

CAP = 0.2


def _label_chunk(Q: np.ndarray) -> np.ndarray:
    return ClearanceLabeller(load_scene("panda-pair"), cap=CAP).clearance(Q, check=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer configurations")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    n_plain, n_fast = (20, 1_000) if args.quick else (60, 6_000)
    scene = load_scene("panda-pair")
    rng = np.random.default_rng(args.seed)
    sets = {
        "uniform": rng.uniform(scene.lower, scene.upper, size=(n_fast, scene.n_active)),
        "near-surface": np.asarray(
            make_chunk(scene, NearSurfaceSampler(), args.seed, 0, n_fast)[1], dtype=float
        ),
    }
    from joblib import Parallel, delayed

    lab = ClearanceLabeller(scene, cap=CAP)
    print(
        f"panda-pair, {len(scene.collision_pairs)} geometry pairs, cap {CAP} m, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'set':<13} {'method':<34} {'configs':>8} {'time [s]':>9} {'labels/s':>9} {'x loop':>7}"
    )
    for name, Q in sets.items():
        t0 = time.perf_counter()
        ref = plain_clearance(scene, Q[:n_plain], cap=CAP)
        t_plain = (time.perf_counter() - t0) / n_plain
        t0 = time.perf_counter()
        mine = lab.clearance(Q)
        t_one = (time.perf_counter() - t0) / len(Q)
        Parallel(n_jobs=2)(delayed(_label_chunk)(Q[:4]) for _ in range(2))  # warm workers
        t0 = time.perf_counter()
        parts = Parallel(n_jobs=2)(delayed(_label_chunk)(c) for c in np.array_split(Q, 8))
        t_two = (time.perf_counter() - t0) / len(Q)
        # the worker processes build their own scene; coal's GJK can differ in the last
        # digits (1e-12 m) between processes
        np.testing.assert_allclose(np.concatenate(parts), mine, rtol=0, atol=1e-9)
        free = ref > 0
        assert np.allclose(mine[:n_plain][free], ref[free], rtol=0, atol=1e-9)
        assert np.array_equal(mine[:n_plain] <= 0, ref <= 0)
        for method, n, t in (
            ("plain loop pin.computeDistances", n_plain, t_plain),
            ("ClearanceLabeller, 1 process", len(Q), t_one),
            ("ClearanceLabeller, 2 processes", len(Q), t_two),
        ):
            print(f"{name:<13} {method:<34} {n:>8} {n * t:>9.2f} {1 / t:>9.0f} {t_plain / t:>7.1f}")
        near = float(np.mean((mine >= 0) & (mine <= 0.05)))
        print(
            f"{name:<13} (fraction with clearance 0-50 mm: {near:.3f}; agree with the loop "
            f"on all {n_plain})"
        )


if __name__ == "__main__":
    main()
