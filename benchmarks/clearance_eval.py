"""Clearance sources against the exact mesh distance, and the exact clearance at the level each
controller keeps.

    .venv/bin/python benchmarks/clearance_eval.py --model M.npz [--clearance-model C.npz]
        [--n 2000] [--seed 0] [--plots DIR] [--json out.json]

Clearance sources: the exact near field (convex hulls, merged per link) and, with
``--clearance-model``, a learned clearance model d̂ (kind ``clearance``).

1. Error [mm] of every clearance source against the exact
   mesh distance (:class:`~multiarm_sca.sim.ground_truth.GroundTruth`): mean absolute and
   99th percentile, on a near-surface set (free configurations with exact clearance 0–50 mm:
   uniform free/collided pairs bisected to the contact surface, then moved a random fraction
   back towards the free end) and on uniform free configurations (both clipped at the cap D of
   the evaluation's near field, 0.2 m).  Witness: near field ≤ exact + 1 µm (hulls contain
   the meshes; 1 µm is GJK's tolerance). Missed at the margin: of the near-surface
   configurations in contact (moved a little past the surface), the fraction a source puts at
   or above the margin; and of those it puts at or above the margin, the fraction in contact.
   ``--plots`` draws predicted against true clearance for each source.
2. The kept level: between uniform free and collided configurations, bisection (40 halvings)
   to the level the controller keeps, Γ = 2 for the classifier and d = m (10 mm) for the near
   field and d̂; the exact mesh clearance there (0.1th, 1st, 50th, 99th percentiles [mm]) and the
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


def plot_predicted(preds: dict[str, np.ndarray], true: np.ndarray, folder: str) -> str:
    """Predicted against exact clearance [mm] on the near-surface set, one panel per source."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(preds), figsize=(4.2 * len(preds), 4), squeeze=False)
    t = 1e3 * true
    for ax, (name, pred) in zip(axes[0], preds.items(), strict=True):
        ax.scatter(t, 1e3 * pred, s=3, alpha=0.4)
        ax.plot([0, 50], [0, 50], "k--", lw=1)
        ax.axhline(1e3 * MARGIN, color="r", lw=0.8, label=f"margin {1e3 * MARGIN:.0f} mm")
        err = np.abs(pred - true) * 1e3
        ax.set_title(f"{name}: mean {err.mean():.2f}, p99 {np.percentile(err, 99):.2f} mm")
        ax.set_xlabel("exact mesh clearance [mm]")
        ax.set_ylabel("predicted clearance [mm]")
        ax.set_xlim(0, 50)
        ax.set_ylim(-10, 80)
        ax.legend(loc="upper left")
    fig.tight_layout()
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "clearance_predicted_vs_true.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="Γ model file of panda-pair")
    p.add_argument("--n", type=int, default=2000, help="segments / points per set")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--clearance-model", help="learned clearance model file (kind clearance)")
    p.add_argument("--plots", metavar="DIR", help="write predicted-vs-true plots here")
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

    sources = {"near field": nf_d}
    if args.clearance_model:
        learned = load_model(args.clearance_model, scene)
        if getattr(learned, "kind", "") != "clearance":
            raise SystemExit(f"{args.clearance_model} is not a clearance model")
        sources["learned d̂"] = lambda q: min(learned.clearance(q), CAP)

    # 1. near-surface and uniform errors, contacts missed at the margin
    near_q, near_true, contact_q = [], [], []
    for a, b in zip(free, col, strict=True):
        s = bisect(lambda q: 1.0 if not gt.collided(q) else -1.0, a, b, steps=20)
        q = s + rng.uniform(0.0, 0.08) * (a - s)
        inside = s + rng.uniform(0.0, 0.02) * (b - s)
        if gt.collided(inside):
            contact_q.append(inside)
        if gt.collided(q):
            continue
        d = gt.min_clearance(q)
        if 0.0 < d <= 0.05:
            near_true.append(d)
            near_q.append(q)
    uni_true = np.minimum([gt.min_clearance(q) for q in free], CAP)
    res: dict = {"uniform_below_cap": int(np.sum(uni_true < CAP)), "sources": {}}
    preds: dict[str, np.ndarray] = {}
    for name, f in sources.items():
        near_pred = np.array([f(q) for q in near_q])
        uni_pred = np.array([f(q) for q in free])
        in_pred = np.array([f(q) for q in contact_q])
        above = np.concatenate([near_pred, in_pred]) >= MARGIN
        hit = np.concatenate([np.zeros(len(near_pred), bool), np.ones(len(in_pred), bool)])
        res["sources"][name] = {
            "near_surface": errors_mm(near_pred, np.array(near_true)),
            "uniform": errors_mm(uni_pred, uni_true),
            "conservative": float(np.mean(near_pred <= np.array(near_true) + 1e-6)),
            "contacts": len(in_pred),
            "contacts_missed_at_margin": float(np.mean(in_pred >= MARGIN)) if len(in_pred) else 0.0,
            "in_contact_of_above_margin": float(hit[above].mean()) if above.any() else 0.0,
        }
        preds[name] = near_pred
    # 2. the kept levels
    levels = {}
    kept = [
        ("classifier Γ = 2", lambda q: model.gamma(q) - 2.0),
        *((f"{n} d = {1e3 * MARGIN:.0f} mm", lambda q, f=f: f(q) - MARGIN)
          for n, f in sources.items()),
    ]  # fmt: skip
    for name, f in kept:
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
    print("\n| source | set | n | mean abs error [mm] | p99 error [mm] |\n|---|---|---:|---:|---:|")
    for name, v in res["sources"].items():
        for k in ("near_surface", "uniform"):
            e = v[k]
            print(f"| {name} | {k.replace('_', '-')} | {e['n']} | {e['mean_mm']:.3f} | "
                  f"{e['p99_mm']:.3f} |")  # fmt: skip
    print(f"\nuniform points below the {CAP} m cap: {res['uniform_below_cap']}")
    print(
        "\n| source | near-surface ≤ exact + 1 µm | contact points | missed at the margin | "
        "in contact among ≥ margin |\n|---|---:|---:|---:|---:|"
    )
    for name, v in res["sources"].items():
        print(f"| {name} | {100 * v['conservative']:.1f} % | {v['contacts']} | "
              f"{100 * v['contacts_missed_at_margin']:.2f} % | "
              f"{100 * v['in_contact_of_above_margin']:.3f} % |")  # fmt: skip
    print("\n| kept level | n | 0.1th [mm] | 1st [mm] | median [mm] | 99th [mm] | in contact |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for k, v in levels.items():
        print(
            f"| {k} | {v['n']} | {v['p0.1_mm']:.1f} | {v['p1_mm']:.1f} | {v['p50_mm']:.1f} | "
            f"{v['p99_mm']:.1f} | {100 * v['contact_fraction']:.2f} % |"
        )
    if args.plots:
        print(f"plot {plot_predicted(preds, np.array(near_true), args.plots)}")
    print(f"\nwall time {res['wall_s']:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
