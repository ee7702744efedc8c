"""Clearance sources against the exact mesh distance, and the exact clearance at the level each
controller keeps.

    .venv/bin/python benchmarks/clearance_eval.py --model M.npz [--n 2000] [--seed 0]

1. Error [mm] of the near-field clearance (convex hulls, merged per link) against the exact
   mesh distance (:class:`~multiarm_sca.sim.ground_truth.GroundTruth`): mean absolute and
   99th percentile, on a near-surface set (free configurations with exact clearance 0–50 mm:
   uniform free/collided pairs bisected to the contact surface, then moved a random fraction
   back towards the free end) and on uniform free configurations (both clipped at the cap D of
   the evaluation's near field, 0.2 m).  Witness: near field ≤ exact + 1 µm (hulls contain
   the meshes; 1 µm is GJK's tolerance).
2. The kept level: between uniform free and collided configurations, bisection (40 halvings)
   to the level the controller keeps, Γ = 2 for the classifier and d = m (10 mm) for the near
   field; the exact mesh clearance there (0.1th, 1st, 50th, 99th percentiles [mm]) and the
   fraction of those points in contact.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from multiarm_sca.runtime import load_model
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.scene import load_scene
from multiarm_sca.sim.ground_truth import GroundTruth

MARGIN = 0.01
CAP = 0.2


def segments(scene, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """``n`` (free, collided) pairs of uniform configurations."""
    lab = CollisionLabeller(scene, n_threads=1)
    free, col = [], []
    while min(len(free), len(col)) < n:
        Q = rng.uniform(scene.lower, scene.upper, size=(20000, scene.n_active))
        L = lab.label(Q)
        free.extend(Q[L > 0])
        col.extend(Q[L < 0])
    return np.array(free[:n]), np.array(col[:n])


def bisect(f, a: np.ndarray, b: np.ndarray, steps: int = 40) -> np.ndarray:
    """The point between a (f > 0) and b (f ≤ 0) where f changes sign (the free side end)."""
    for _ in range(steps):
        m = 0.5 * (a + b)
        if f(m) > 0:
            a = m
        else:
            b = m
    return a


def errors_mm(pred: np.ndarray, true: np.ndarray) -> dict:
    e = 1e3 * np.abs(pred - true)
    return {"n": len(e), "mean_mm": float(e.mean()), "p99_mm": float(np.percentile(e, 99))}


def level_stats(d: np.ndarray, contact: np.ndarray) -> dict:
    mm = 1e3 * d
    out = {f"p{p}_mm": float(np.percentile(mm, p)) for p in (0.1, 1, 50, 99)}
    out["contact_fraction"] = float(contact.mean())
    out["n"] = len(d)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="Γ model file of panda-pair")
    p.add_argument("--n", type=int, default=2000, help="segments / points per set")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="write the results here")
    args = p.parse_args()
    t0 = time.perf_counter()
    scene = load_scene("panda-pair")
    model = load_model(args.model, scene)
    gt = GroundTruth(scene)
    nf = NearField(scene, activation=CAP, max_rows=128)
    rng = np.random.default_rng(args.seed)
    free, col = segments(scene, args.n, rng)

    def nf_d(q: np.ndarray) -> float:
        return min(nf.evaluate(q).min_distance, CAP)

    # 1. near-surface and uniform errors
    near_pred, near_true = [], []
    for a, b in zip(free, col, strict=True):
        s = bisect(lambda q: 1.0 if not gt.collided(q) else -1.0, a, b, steps=20)
        q = s + rng.uniform(0.0, 0.08) * (a - s)
        if gt.collided(q):
            continue
        d = gt.min_clearance(q)
        if 0.0 < d <= 0.05:
            near_true.append(d)
            near_pred.append(nf_d(q))
    uni_pred = np.array([nf_d(q) for q in free])
    uni_true = np.minimum([gt.min_clearance(q) for q in free], CAP)
    res: dict = {
        "near_surface": errors_mm(np.array(near_pred), np.array(near_true)),
        "uniform": errors_mm(uni_pred, uni_true),
        "uniform_below_cap": int(np.sum(uni_true < CAP)),
        "near_surface_conservative": float(
            np.mean(np.array(near_pred) <= np.array(near_true) + 1e-6)
        ),
    }
    # 2. the kept levels
    levels = {}
    for name, f in (
        ("classifier Γ = 2", lambda q: model.gamma(q) - 2.0),
        (f"near field d = {1e3 * MARGIN:.0f} mm", lambda q: nf_d(q) - MARGIN),
    ):
        d, contact = [], []
        for a, b in zip(free, col, strict=True):
            if f(a) <= 0 or f(b) > 0:
                continue
            q = bisect(f, a, b)
            hit = gt.collided(q)
            contact.append(hit)
            d.append(min(gt.min_clearance(q), 0.0) if hit else gt.min_clearance(q))
        levels[name] = level_stats(np.array(d), np.array(contact))
    res["kept_level"] = levels
    res["wall_s"] = time.perf_counter() - t0

    print(f"model {args.model}, {args.n} segments, seed {args.seed}")
    print("\n| set | n | mean abs error [mm] | p99 error [mm] |\n|---|---:|---:|---:|")
    for k in ("near_surface", "uniform"):
        v = res[k]
        print(f"| near field, {k.replace('_', '-')} | {v['n']} | {v['mean_mm']:.3f} | "
              f"{v['p99_mm']:.3f} |")  # fmt: skip
    print(f"\nuniform points below the {CAP} m cap: {res['uniform_below_cap']}")
    print(f"near-surface points where near field ≤ exact + 1 µm: "
          f"{100 * res['near_surface_conservative']:.1f} %")  # fmt: skip
    print("\n| kept level | n | 0.1th [mm] | 1st [mm] | median [mm] | 99th [mm] | in contact |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for k, v in levels.items():
        print(
            f"| {k} | {v['n']} | {v['p0.1_mm']:.1f} | {v['p1_mm']:.1f} | {v['p50_mm']:.1f} | "
            f"{v['p99_mm']:.1f} | {100 * v['contact_fraction']:.2f} % |"
        )
    print(f"\nwall time {res['wall_s']:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
