"""Time per point of DS modulation, batched and single, against the peers, same run.

    .venv/bin/python benchmarks/modulation.py [--quick]

Peers:
* the reference library (Huber's ``dynamic_obstacle_avoidance`` with ``vartools``) is not
  installable from PyPI (``pip download --no-deps dynamic_obstacle_avoidance``: no matching
  distribution; ``vartools`` on PyPI is an unrelated finance package), so its per-point
  figures from the issue are the anchor: ≈ 0.75–1.5 ms per point with one obstacle;
* a straightforward per-point loop of our own (explicit ``E``, ``D``, ``E⁻¹`` for each
  obstacle with ``numpy.linalg.inv``, Python loops over points and obstacles, the style of the
  reference), checked to give the same velocities as the batched call.

Columns: batched = ``ModulatedDS.evaluate`` on N points / N; single = one ``velocity(x)``
call; loop = the per-point loop / N; ratios = anchor (0.75 ms, the fast end) / ours.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from multiarm_sca.runtime.modulation import (
    Cuboid,
    Ellipsoid,
    LinearDS,
    ModulatedDS,
    Obstacle,
    Sphere,
    StarShaped,
    build_basis,
)

REFERENCE_MS = (0.75, 1.5)  # per point, one obstacle (issue 6)
TARGET_RATIO = 100.0


def _star_radius(U: np.ndarray) -> np.ndarray:
    return 0.8 + 0.2 * U[:, 0] * U[:, 1]


def _star_radius_gradient(U: np.ndarray) -> np.ndarray:
    G = np.zeros_like(U)
    G[:, 0], G[:, 1] = 0.2 * U[:, 1], 0.2 * U[:, 0]
    return G


def make_obstacles(dim: int, k: int, rng: np.random.Generator) -> list[Obstacle]:
    """k obstacles cycling sphere, rotated ellipsoid, smooth box, star, on a ring."""
    q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    out: list[Obstacle] = []
    for i in range(k):
        c = np.zeros(dim)
        ang = 2 * np.pi * i / max(k, 1)
        c[0], c[1] = 4.0 * np.cos(ang), 4.0 * np.sin(ang)
        kind = i % 4
        if kind == 0:
            out.append(Sphere(c, 0.8))
        elif kind == 1:
            out.append(Ellipsoid(c, np.linspace(0.5, 1.0, dim), orientation=q))
        elif kind == 2:
            out.append(Cuboid(c, np.linspace(0.4, 0.8, dim), orientation=q))
        else:
            out.append(StarShaped(c, _star_radius, _star_radius_gradient))
    return out


def naive_velocity(ds: ModulatedDS, x: np.ndarray) -> np.ndarray:
    """Per-point reference-style evaluation: explicit E D E⁻¹ per obstacle, Python loops."""
    f = ds.nominal(x[None])[0]
    gam, nrm, ref = [], [], []
    for o in ds.obstacles:
        g, grad = o.gamma_and_gradient(x[None])
        gam.append(float(g[0]))
        nrm.append(grad[0] / np.linalg.norm(grad[0]))
        d = x - o.center
        ref.append(d / np.linalg.norm(d))
    v = f.copy()
    k = len(gam)
    for i, o in enumerate(ds.obstacles):
        w = 1.0
        for j in range(k):
            if j != i:
                gj, gi = max(gam[j] - 1.0, 1e-12), max(gam[i] - 1.0, 1e-12)
                w *= gj / (gj + gi)
        inv = w / max(gam[i], 0.5) ** (1.0 / o.reactivity)
        towards = float(nrm[i] @ v) < 0.0
        lam0 = 1.0 - o.repulsion * inv if towards else abs(1.0 - inv)
        lam_t = 1.0 + inv
        E = build_basis(nrm[i][None], ref[i][None])[0]
        D = np.diag([lam0] + [lam_t] * (len(x) - 1))
        v = E @ D @ np.linalg.inv(E) @ v
    return v


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(quick: bool) -> int:
    n_batch = 2_000 if quick else 10_000
    n_single = 300 if quick else 2_000
    n_loop = 50 if quick else 300
    rng = np.random.default_rng(0)
    rows = []
    for dim in (2, 3):
        for k in (1, 3, 10):
            obs = make_obstacles(dim, k, rng)
            ds = ModulatedDS(LinearDS(np.zeros(dim)), obs)
            X = rng.uniform(-6, 6, size=(n_batch, dim))
            X = X[ds.gammas(X).min(axis=1) > 1.0]
            ds.evaluate(X[:10])
            t_batch = _best(lambda ds=ds, X=X: ds.evaluate(X), 3 if quick else 5) / len(X)
            xs = X[:n_single]

            def singles(ds=ds, xs=xs):
                for x in xs:
                    ds.velocity(x)

            t_single = _best(singles, 3) / len(xs)
            xl = X[:n_loop]

            def loop(ds=ds, xl=xl):
                for x in xl:
                    naive_velocity(ds, x)

            t_loop = _best(loop, 3) / len(xl)
            ref = np.stack([naive_velocity(ds, x) for x in xl])
            err = float(np.max(np.abs(ref - ds.evaluate(xl))))
            if err > 1e-9:
                print(f"mismatch batched vs per-point loop: {err:.3g}", file=sys.stderr)
                return 1
            rows.append((dim, k, len(X), t_batch, t_single, t_loop))
    anchor = REFERENCE_MS[0] * 1e-3
    print(
        f"DS modulation, time per point (N of {n_batch} uniform points in the free space, "
        "best of repeats)"
    )
    print(
        f"reference anchor: {REFERENCE_MS[0]}-{REFERENCE_MS[1]} ms per point, 1 obstacle "
        "(dynamic_obstacle_avoidance: not installable from PyPI)"
    )
    print()
    head = (
        "| d | obstacles | N | batched µs/pt | single µs/call | per-point loop µs/pt | "
        "anchor / batched | anchor / single | loop / batched |"
    )
    print(head)
    print("|" + "---|" * 9)
    ok = True
    for dim, k, n, tb, ts, tl in rows:
        print(
            f"| {dim} | {k} | {n} | {tb * 1e6:.3f} | {ts * 1e6:.1f} | {tl * 1e6:.1f} | "
            f"{anchor / tb:.0f}× | {anchor / ts:.1f}× | {tl / tb:.0f}× |"
        )
        if k == 1:
            ok &= anchor / tb >= TARGET_RATIO
    print()
    print(
        f"target ≥ {TARGET_RATIO:.0f}× the reference per point, batched, 1 obstacle: "
        f"{'met' if ok else 'NOT met'}"
    )
    return 0 if ok else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer points and repeats")
    return run(p.parse_args().quick)


if __name__ == "__main__":
    sys.exit(main())
