"""Collision labelling throughput on panda-pair, side by side, in one run.

Compares a plain Python loop over ``pin.computeCollisions``, the python-fcl cross-check
labeller and the project's labeller (coal broad-phase pool, ``computeCollisionsInParallel``)
on 1 and 2 threads, on the same uniform configurations; checks that all agree; and estimates
the time to produce a 5.4 M-point balanced 50/50 dataset from the measured labelling rate,
base collision rate and feature cost (plus the measured time of ``datasets/paper-balanced.zarr``
if it exists).

    .venv/bin/python benchmarks/labelling.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from multiarm_sca.sampling import (
    BoundarySampler,
    CollisionLabeller,
    DatasetError,
    FclLabeller,
    make_chunk,
    open_dataset,
)
from multiarm_sca.scene import load_scene

PAPER_N = 5_400_000
PAPER_DATASET = Path(__file__).resolve().parents[1] / "datasets" / "paper-balanced.zarr"


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def plain_loop(scene, Q):
    model, gm = scene.model, scene.geom_model
    data, gd = model.createData(), gm.createData()
    return np.array(
        [pin.computeCollisions(model, data, gm, gd, q, True) for q in scene.to_pinocchio(Q)]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer configurations (~20 s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    n_slow, n_fast = (2_000, 100_000) if args.quick else (10_000, 500_000)
    scene = load_scene("panda-pair")
    rng = np.random.default_rng(args.seed)
    Q = rng.uniform(scene.lower, scene.upper, size=(n_fast, scene.n_active))
    rows = []

    ref, t = timed(plain_loop, scene, Q[:n_slow])
    rows.append(("plain loop pin.computeCollisions", n_slow, t, None))
    fcl_lab, t = timed(FclLabeller(scene).collided, Q[:n_slow])
    rows.append(("python-fcl (FclLabeller)", n_slow, t, (fcl_lab == ref).mean()))
    project = {}
    for threads in (1, 2):
        lab = CollisionLabeller(scene, n_threads=threads)
        lab.collided(Q[:1000])  # warm up
        out, t = timed(lab.collided, Q)
        project[threads] = (out, n_fast / t)
        rows.append(
            (
                f"CollisionLabeller, {threads} thread{'s' * (threads > 1)}",
                n_fast,
                t,
                (out[:n_slow] == ref).mean(),
            )
        )
    base = rows[0][1] / rows[0][2]
    print(
        f"panda-pair, {len(scene.collision_pairs)} geometry pairs, uniform configurations, "
        f"os.cpu_count() = {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'method':<36} {'configs':>9} {'time [s]':>9} {'labels/s':>10} {'× loop':>8} "
        f"{'agree w/ loop':>14}"
    )
    for name, n, t, agree in rows:
        rate = n / t
        print(
            f"{name:<36} {n:>9} {t:>9.2f} {rate:>10.0f} {rate / base:>8.1f} "
            f"{'—' if agree is None else f'{agree:.4f}':>14}"
        )
    if not np.array_equal(project[1][0], project[2][0]):
        raise SystemExit("1- and 2-thread labels differ")

    # agreement where it is hardest: configurations within 1e-3 rad of the boundary
    _, qb, lb, _, _ = make_chunk(scene, BoundarySampler(tol=1e-3), args.seed, 0, n_slow // 5)
    agree_b = (FclLabeller(scene).label(qb.astype(float)) == lb).mean()
    print(
        f"coal vs python-fcl agreement on {len(lb)} boundary configurations (tol 1e-3 rad): "
        f"{agree_b:.4f}"
    )

    # 5.4 M balanced 50/50: draws = 2.7 M collided / base rate, all labelled; φ for 5.4 M rows
    p = project[2][0].mean()
    rate2 = project[2][1]
    n_feat = 2000
    _, t_feat = timed(scene.features, Q[:n_feat], False, np.float32)
    draws = 0.5 * PAPER_N / p
    t_label = draws / rate2
    t_phi = PAPER_N * t_feat / n_feat / 2  # two worker processes
    print()
    print(f"base collision rate (uniform): {p:.5f} ({int(project[2][0].sum())} of {n_fast})")
    print(
        f"5.4 M balanced 50/50 dataset, extrapolated: {draws / 1e6:.0f} M uniform draws at "
        f"{rate2 / 1e3:.0f} k labels/s = {t_label / 60:.1f} min, + features "
        f"{t_feat / n_feat * 1e6:.1f} µs/config on 2 workers = {t_phi / 60:.1f} min; "
        f"total ≈ {(t_label + t_phi) / 60:.1f} min"
    )
    try:
        ds = open_dataset(PAPER_DATASET)
        print(
            f"measured: {PAPER_DATASET.name}, {ds.n} rows, generated in "
            f"{ds.attrs['generation_seconds'] / 60:.1f} min "
            f"(base rate {ds.attrs['base_collision_rate']:.5f} over {ds.attrs['n_seen']} draws)"
        )
    except DatasetError as exc:
        print(f"measured: not available ({exc})")


if __name__ == "__main__":
    main()
