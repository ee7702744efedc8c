"""Fitting the learned clearance d̂(q) of one arm pair (the model of
:mod:`multiarm_sca.runtime.clearance`), its calibration and its metrics.

Training rows are (configuration, body pair) pairs whose capsule distance is below the cap D:
each body pair k gets a ridge regression of the residual ``y = d_k − c_k`` (d_k the exact
distance of the two bodies' convex hulls, the minimum over their geometry pairs; c_k the
capsule distance) on ``M`` Gaussian basis functions of its standardised input (centres drawn
from its rows, the near-contact rows first), the input itself and a constant. The
calibration offset is the smallest δ ≥ 0 with which, on held-out configurations, at most
``target`` of those predicted at or above the margin are in contact.

With ``geometry="support"`` (the default) the geometric term is the support gap g_k of the
bodies' convex hulls (:mod:`multiarm_sca.runtime.support_gap`) instead of the capsule
distance, the residual is ``y = d_k − g_k`` with g_k as its last input, and the calibration
is a monotone piecewise-linear map (:func:`calibration_knots`) that moves only the raw
values near the margin's level instead of all of them.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from multiarm_sca.learning.errors import TrainingDataError
from multiarm_sca.runtime.clearance import ClearanceModel, segment_closest
from multiarm_sca.runtime.clearance_file import N_INPUTS, ClearanceModelFile
from multiarm_sca.runtime.support_gap import default_cones, support_gap_local
from multiarm_sca.scene import Scene
from multiarm_sca.scene.bodies import body_pairs, scene_bodies

#: near-surface band of the metrics [m]
NEAR_BAND = (0.0, 0.05)
#: default RBF γ in the standardised input space (≈ 1 / n_inputs)
DEFAULT_GAMMA = 0.08
#: default ridge weight per row
DEFAULT_RIDGE = 1e-4
#: step above a contact's predicted value when choosing the offset [m]
CALIBRATION_STEP = 1e-9
#: default margin [m] of the calibration
DEFAULT_MARGIN = 0.01


@dataclass
class PairInputs:
    """Inputs of every (configuration, body pair) row: capsule distance, x, closest
    points."""

    cap_d: np.ndarray  # (N, P)
    x: np.ndarray  # (N, P, 13)


def pair_inputs(scene: Scene, Q: np.ndarray, segments, radius, points, joints, pairs) -> PairInputs:
    """Capsule distances (N, P) and residual inputs (N, P, 13) of the body pairs for Q."""
    model, data = scene.model, scene.model.createData()
    Qp = scene.to_pinocchio(np.asarray(Q, dtype=float))
    N, B = len(Qp), len(joints)
    R = np.empty((N, B, 3, 3))
    t = np.empty((N, B, 3))
    for n, q in enumerate(Qp):
        pin.forwardKinematics(model, data, q)
        for b, jid in enumerate(joints):
            R[n, b] = data.oMi[int(jid)].rotation
            t[n, b] = data.oMi[int(jid)].translation
    i, j = pairs[:, 0], pairs[:, 1]
    seg = np.einsum("nbij,bkj->nbki", R, segments) + t[:, :, None]
    si, sj = seg[:, i], seg[:, j]
    s, tt = segment_closest(si[..., 0, :], si[..., 1, :], sj[..., 0, :], sj[..., 1, :])
    wi = si[..., 0, :] + s[..., None] * (si[..., 1, :] - si[..., 0, :])
    wj = sj[..., 0, :] + tt[..., None] * (sj[..., 1, :] - sj[..., 0, :])
    cap_d = np.linalg.norm(wj - wi, axis=-1) - radius[i] - radius[j]
    Pj = np.einsum("npij,pkj->npki", R[:, j], points[j]) + t[:, j][:, :, None]
    xloc = np.einsum("npki,npij->npkj", Pj - t[:, i][:, :, None], R[:, i])
    x = np.concatenate([xloc.reshape(N, len(pairs), 12), cap_d[..., None]], axis=-1)
    return PairInputs(cap_d, x)


def hull_points(bodies) -> np.ndarray:
    """Convex-hull vertices of every body in its joint frame, padded by repeating the first
    one to a common count: (B, V, 3) [m]."""
    from scipy.spatial import ConvexHull, QhullError

    out = []
    for V in bodies.vertices:
        try:
            out.append(V[ConvexHull(V).vertices])
        except (QhullError, ValueError):  # flat or tiny vertex sets: keep all
            out.append(V)
    width = max(len(h) for h in out)
    return np.stack([np.vstack([h, np.repeat(h[:1], width - len(h), 0)]) for h in out])


def support_inputs(
    scene: Scene, Q: np.ndarray, bodies, pairs: np.ndarray, hull: np.ndarray, cones, rows
) -> np.ndarray:
    """Support gaps (N, P) [m] of the body pairs for Q where ``rows`` (N, P) is set (NaN
    elsewhere), searched from the bodies' centre directions as the runtime does."""
    model, data = scene.model, scene.model.createData()
    Qp = scene.to_pinocchio(np.asarray(Q, dtype=float))
    N, P = rows.shape
    out = np.full((N, P), np.nan)
    step = 4000
    for start in range(0, N, step):
        sl = slice(start, min(N, start + step))
        n = sl.stop - sl.start
        R = np.empty((n, len(bodies.joint), 3, 3))
        t = np.empty((n, len(bodies.joint), 3))
        for a, q in enumerate(Qp[sl]):
            pin.forwardKinematics(model, data, q)
            for b, jid in enumerate(bodies.joint):
                R[a, b] = data.oMi[int(jid)].rotation
                t[a, b] = data.oMi[int(jid)].translation
        rr, kk = np.nonzero(rows[sl])
        if len(rr) == 0:
            continue
        i, j = pairs[kk, 0], pairs[kk, 1]
        ci = np.einsum("nij,nj->ni", R[rr, i], bodies.segments[i].mean(1)) + t[rr, i]
        cj = np.einsum("nij,nj->ni", R[rr, j], bodies.segments[j].mean(1)) + t[rr, j]
        u0 = cj - ci  # the centres' direction, as the runtime
        norm = np.linalg.norm(u0, axis=1)
        u0 /= np.maximum(norm, 1e-12)[:, None]
        u0[norm <= 1e-12] = (0.0, 0.0, 1.0)
        g = np.empty(len(rr))
        for k in np.unique(kk).tolist():  # one pair at a time: its hulls are fixed
            a, b = int(pairs[k, 0]), int(pairs[k, 1])
            of_k = np.flatnonzero(kk == k)
            for c0 in range(0, len(of_k), 256):  # blocks that stay in the cache
                c = of_k[c0 : c0 + 256]
                g[c] = support_gap_local(
                    hull[a],
                    hull[b],
                    R[rr[c], a],
                    t[rr[c], a],
                    R[rr[c], b],
                    t[rr[c], b],
                    u0[c],
                    cones,
                )
        out[sl][rr, kk] = g
    return out


def _targets_chunk(scene_spec, Q: np.ndarray, cap: float, arm_pair, geom_to_body) -> np.ndarray:
    from multiarm_sca.sampling.clearance import ClearanceLabeller
    from multiarm_sca.scene import Scene as _Scene

    scene = _Scene(scene_spec) if not isinstance(scene_spec, _Scene) else scene_spec
    lab = ClearanceLabeller(scene, cap=cap, arm_pair=arm_pair)
    G = lab.hull_pair_distances(Q, check=False)  # (n, n_geom_pairs)
    n_bp = int(geom_to_body.max()) + 1
    out = np.full((len(Q), n_bp), cap)
    for g, k in enumerate(geom_to_body.tolist()):
        if k >= 0:
            np.minimum(out[:, k], G[:, g], out=out[:, k])
    return out


def body_pair_targets(
    scene: Scene, Q: np.ndarray, cap: float, arm_pair, pairs: np.ndarray, n_jobs: int = 1
) -> np.ndarray:
    """Convex-hull distances (N, P) [m] of the body pairs (min over their geometry pairs),
    capped, computed on ``n_jobs`` processes."""
    from multiarm_sca.sampling.clearance import ClearanceLabeller

    bodies = scene_bodies(scene)
    geom_body = {g: b for b, gs in enumerate(bodies.geometries) for g in gs}
    index = {(int(a), int(b)): k for k, (a, b) in enumerate(pairs)}
    lab = ClearanceLabeller(scene, cap=cap, arm_pair=arm_pair)
    g2b = np.full(len(lab.pairs), -1)
    for g, (gi, gj) in enumerate(lab.pairs.tolist()):
        bi, bj = geom_body.get(gi), geom_body.get(gj)
        if bi is None or bj is None:
            continue
        key = (bi, bj) if (bi, bj) in index else (bj, bi)
        g2b[g] = index.get(key, -1)
    if g2b.max() < len(pairs) - 1:  # make the output width P
        g2b = np.append(g2b, -1)
    chunks = np.array_split(np.arange(len(Q)), max(1, min(len(Q) // 500, 64)))
    if n_jobs == 1 or len(chunks) == 1:
        parts = [_targets_chunk(scene, Q[c], cap, arm_pair, g2b) for c in chunks]
    else:
        from joblib import Parallel, delayed

        parts = Parallel(n_jobs=n_jobs)(
            delayed(_targets_chunk)(scene.spec, Q[c], cap, arm_pair, g2b) for c in chunks
        )
    out = np.concatenate(parts, axis=0)
    return np.hstack([out, np.full((len(Q), len(pairs) - out.shape[1]), cap)])[:, : len(pairs)]


def _design(Z: np.ndarray, C: np.ndarray, gamma: float) -> np.ndarray:
    D = (Z * Z).sum(1)[:, None] - 2.0 * Z @ C.T + (C * C).sum(1)[None]
    return np.hstack([np.exp(-gamma * np.maximum(D, 0.0)), Z, np.ones((len(Z), 1))])


def fit_pair(
    x: np.ndarray,
    y: np.ndarray,
    near: np.ndarray,
    M: int,
    gamma: float,
    ridge: float,
    rng,
    clip_margin: float = 0.01,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[float, float]]:
    """Residual model of one pair: ``(centres (M, 13), weights (M + 14,), mean, scale,
    (lo, hi))`` from inputs x (n, 13), residual targets y (n,), near-contact mask."""
    n = len(y)
    if n < 2 * N_INPUTS:  # too few rows: the constant lower end of what was seen
        lo = float(y.min()) if n else 0.0
        w = np.zeros(M + N_INPUTS + 1)
        w[-1] = lo
        return np.zeros((M, N_INPUTS)), w, np.zeros(N_INPUTS), np.ones(N_INPUTS), (lo, lo)
    mu = x.mean(axis=0)
    sd = x.std(axis=0)
    sd = np.where(sd > 1e-9, sd, 1.0)
    Z = (x - mu) / sd
    pool = np.flatnonzero(near) if near.sum() >= M else np.arange(n)
    pick = rng.choice(pool, size=min(M, len(pool)), replace=False)
    C = np.zeros((M, N_INPUTS))
    C[: len(pick)] = Z[pick]
    A: np.ndarray = np.zeros((M + N_INPUTS + 1,) * 2)
    b: np.ndarray = np.zeros(M + N_INPUTS + 1)
    wt = np.where(near, 1.0, 0.3)
    for start in range(0, n, 20000):
        F = _design(Z[start : start + 20000], C, gamma)
        if len(pick) < M:
            F[:, len(pick) : M] = 0.0
        Fw = F * wt[start : start + 20000, None]
        A += Fw.T @ F
        b += Fw.T @ y[start : start + 20000]
    A[np.diag_indices_from(A)] += ridge * wt.sum()
    w = np.linalg.solve(A, b)
    return C, w, mu, sd, (float(y.min()) - clip_margin, float(y.max()) + clip_margin)


def allocate_basis(n_near: np.ndarray, total: int) -> np.ndarray:
    """Basis functions per pair (P,) for a total budget: proportional to the square root of
    each pair's near-contact rows (pairs that are often the closest get more), at most four
    times the mean, at least one where a pair has near rows, none where it has none."""
    n_near = np.asarray(n_near, dtype=float)
    P = len(n_near)
    if P == 0 or n_near.sum() == 0:
        return np.ones(P, dtype=int)
    share = np.sqrt(n_near)
    raw = total * share / share.sum()
    raw = np.minimum(raw, 4.0 * total / P)
    sizes = np.floor(raw).astype(int)
    sizes[(n_near > 0) & (sizes < 1)] = 1
    return sizes


@dataclass
class ClearanceFit:
    """A fitted clearance model and what was measured while fitting."""

    model_file: ClearanceModelFile
    fit_seconds: float
    target_seconds: float
    n_rows: int
    calibration: dict[str, Any] = field(default_factory=dict)


def fit_clearance(
    scene: Scene,
    Q: np.ndarray,
    arms: tuple[str, str],
    *,
    cap: float,
    n_basis: int,
    gamma: float = DEFAULT_GAMMA,
    ridge: float = DEFAULT_RIDGE,
    n_jobs: int = 1,
    seed: int = 0,
    verbose: bool = False,
    geometry: str = "support",
) -> ClearanceFit:
    """Fit the per-pair residuals on configurations Q (N, n_active) of the arm pair, with
    ``n_basis`` basis functions per pair on average (:func:`allocate_basis`), on top of the
    ``geometry`` term: ``"support"`` (hull support gaps) or ``"capsule"``."""
    if geometry not in ("support", "capsule"):
        raise TrainingDataError(f"geometry must be 'support' or 'capsule', got {geometry!r}")
    if n_basis < 1:
        raise TrainingDataError(
            f"the mean number of basis functions per pair must be ≥ 1, got {n_basis}"
        )
    a, b = sorted(scene.arm_index(x) for x in arms)
    bodies = scene_bodies(scene)
    pairs = body_pairs(scene, bodies, (a, b))
    if len(pairs) == 0:
        raise TrainingDataError(f"arms {arms} have no body pairs with checked geometry pairs")
    t0 = time.perf_counter()
    targets = body_pair_targets(scene, Q, cap, (a, b), pairs, n_jobs=n_jobs)
    t_targets = time.perf_counter() - t0
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    P = len(pairs)
    hull = cones = None
    if geometry == "support":
        hull, cones = hull_points(bodies), default_cones()
    # per pair: residual inputs x, geometric term and the capsule distance of its rows (rows:
    # both the capsule distance and the target below the cap), collected chunk by chunk
    xs: list[list[np.ndarray]] = [[] for _ in range(P)]
    geo: list[list[np.ndarray]] = [[] for _ in range(P)]
    caps: list[list[np.ndarray]] = [[] for _ in range(P)]
    ys: list[list[np.ndarray]] = [[] for _ in range(P)]
    for start in range(0, len(Q), 20000):
        c = slice(start, min(len(Q), start + 20000))
        inp = pair_inputs(
            scene, Q[c], bodies.segments, bodies.radius, bodies.points, bodies.joint, pairs
        )
        rows = (inp.cap_d < cap) & (targets[c] < cap)
        if hull is not None:
            g = support_inputs(scene, Q[c], bodies, pairs, hull, cones, rows)
            base = np.where(rows, g, inp.cap_d)
            inp.x[..., -1] = base
        else:
            base = inp.cap_d
        for k in range(P):
            r = rows[:, k]
            xs[k].append(inp.x[r, k])
            geo[k].append(base[r, k])
            caps[k].append(inp.cap_d[r, k])
            ys[k].append(targets[c][r, k])
        del inp
    X = [np.concatenate(v) if v else np.zeros((0, N_INPUTS)) for v in xs]
    G = [np.concatenate(v) for v in geo]
    Y = [np.concatenate(v) for v in ys]
    support_bounds = np.zeros((P, 2))
    for k in range(P):
        if len(G[k]):
            diff = G[k] - np.concatenate(caps[k])
            # pruning bounds of g − c, widened by 5 mm beyond what was seen
            support_bounds[k] = (float(diff.min()) - 0.005, float(diff.max()) + 0.005)
    del caps
    near_of = [Y[k] < NEAR_BAND[1] + 0.01 for k in range(P)]
    sizes = allocate_basis(np.array([n.sum() for n in near_of]), n_basis * P)
    M = int(max(1, sizes.max()))
    centres = np.zeros((P, M, N_INPUTS))
    weights = np.zeros((P, M + N_INPUTS + 1))
    mean = np.zeros((P, N_INPUTS))
    scale = np.ones((P, N_INPUTS))
    bounds = np.zeros((P, 2))
    n_rows = 0
    for k in range(P):
        near, n_k = near_of[k], len(Y[k])
        y = Y[k] - G[k]
        n_rows += n_k
        mk = int(max(1, sizes[k]))
        # residual clip: what was seen ± 10 mm (capsules) or ± 3 mm (support gaps, whose
        # residuals are a few mm)
        C, w, mean[k], scale[k], bounds[k] = fit_pair(
            X[k], y, near, mk, gamma, ridge, rng, 0.003 if hull is not None else 0.01
        )
        centres[k, :mk] = C
        weights[k, :mk] = w[:mk]  # basis weights; padded basis functions have weight 0
        weights[k, M:] = w[mk:]  # linear part and constant
        if verbose and n_k:
            print(
                f"  pair {bodies.names[pairs[k, 0]]}-{bodies.names[pairs[k, 1]]}: "
                f"{n_k} rows, {mk} basis functions"
            )
    seconds = time.perf_counter() - t0
    mf = ClearanceModelFile(
        body_joint=bodies.joint.astype(np.int64),
        body_segments=bodies.segments,
        body_radius=bodies.radius,
        body_points=bodies.points,
        pairs=pairs,
        centres=centres,
        weights=weights,
        input_mean=mean,
        input_scale=scale,
        residual_bounds=bounds,
        rbf_gamma=gamma,
        cap=cap,
        offset=0.0,
        margin=DEFAULT_MARGIN,
        arms=(str(arms[0]), str(arms[1])),
        scene_fingerprint=scene.fingerprint,
        metadata={"scene": scene.name, "body_names": list(bodies.names)},
    )
    if geometry == "support":
        mf.hull_points = hull
        mf.search_cones = cones
        mf.support_bounds = support_bounds
        mf.calibration_knots = identity_knots(cap)
    return ClearanceFit(mf, seconds, t_targets, n_rows)


def identity_knots(cap: float) -> np.ndarray:
    """Calibration knots of the identity map."""
    return np.array([[0.0, 0.0], [float(cap), float(cap)]])


def calibration_knots(
    raw: np.ndarray,
    true: np.ndarray,
    margin: float,
    target: float = 0.001,
    widths: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, float("inf")),
) -> tuple[np.ndarray, float, float]:
    """The calibration map of raw minima: knots (K, 2) [m], the offset δ at the margin and
    the blend width w [m] (inf: none).

    δ = :func:`calibration_offset` of the raw values (on held-out configurations, at most
    ``target`` of those with a raw value ≥ τ = margin + δ are in contact). Every candidate map
    sends τ to the margin and is strictly increasing, so exactly the configurations with raw
    value ≥ τ are kept at the margin: the calibration rule holds as for a constant offset.
    Below τ the map either shifts by −δ or sends [0, τ] linearly onto [0, margin] (values
    below 0 unchanged); above τ it blends back to the identity over w = δ·widths[i] (slope
    1 + 1/widths[i]) or, for an infinite width, keeps the shift (the constant offset is the
    candidate "shift, inf"). The candidate with the smallest mean absolute error on the
    held-out near-surface rows (true clearance 0–50 mm) is returned. δ = 0 gives the
    identity."""
    raw, true = np.asarray(raw, dtype=float), np.asarray(true, dtype=float)
    delta = calibration_offset(raw, true, margin, target)
    cap = float(max(raw.max(initial=0.0), true.max(initial=0.0), margin)) + 1.0
    if delta <= 0.0:
        return identity_knots(cap), 0.0, 0.0
    tau = margin + delta
    near = (true >= NEAR_BAND[0]) & (true <= NEAR_BAND[1])
    heads = [[[tau - 1.0, margin - 1.0]]]  # shift by −δ
    if margin > 0:
        heads.append([[0.0, 0.0]])  # [0, τ] onto [0, margin]
    best: tuple[float, np.ndarray, float] | None = None
    for head in heads:
        for f in widths:
            w = delta * f
            tail = [[tau + 1.0, margin + 1.0]] if not np.isfinite(w) else [[tau + w, tau + w]]
            knots = np.array([*head, [tau, margin], *tail])
            mapped = apply_knots(knots, raw)
            err = float(np.abs(mapped - true)[near].mean()) if near.any() else 0.0
            if best is None or err < best[0]:
                best = (err, knots, w)
    assert best is not None
    return best[1], float(delta), float(best[2])


def apply_knots(knots: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The piecewise-linear map through ``knots`` (slope 1 outside them) at x [m]."""
    kx, ky = knots[:, 0], knots[:, 1]
    x = np.asarray(x, dtype=float)
    y = np.interp(x, kx, ky)
    y = np.where(x < kx[0], x - kx[0] + ky[0], y)
    return np.where(x > kx[-1], x - kx[-1] + ky[-1], y)


def calibration_offset(
    predicted: np.ndarray, true: np.ndarray, margin: float, target: float = 0.001
) -> float:
    """Smallest δ ≥ 0 such that among the configurations with ``predicted − δ ≥ margin`` at
    most a fraction ``target`` are in contact (``true ≤ 0``) [m]."""
    v = np.asarray(predicted, dtype=float) - margin
    contact = np.asarray(true) <= 0.0
    vc = np.sort(v[contact])
    va = np.sort(v)
    # candidates: 0, and just above each contact's value (1 nm: far above rounding, far
    # below any distance that matters)
    for d in np.concatenate([[0.0], vc[vc >= 0.0] + CALIBRATION_STEP]):
        missed = len(vc) - np.searchsorted(vc, d, side="left")
        kept = len(va) - np.searchsorted(va, d, side="left")
        if missed <= target * kept:
            return float(d)
    return float(vc[-1] + CALIBRATION_STEP) if len(vc) else 0.0


def clearance_metrics(predicted: np.ndarray, true: np.ndarray, margin: float) -> dict[str, Any]:
    """Errors [mm] on the near-surface band (true in 0–50 mm) and on all rows, and
    ``missed_at_margin``: the fraction in contact among those predicted ≥ the margin."""
    predicted, true = np.asarray(predicted, dtype=float), np.asarray(true, dtype=float)
    err = np.abs(predicted - true) * 1e3
    near = (true >= NEAR_BAND[0]) & (true <= NEAR_BAND[1])
    kept = predicted >= margin
    return {
        "n": len(true),
        "n_near": int(near.sum()),
        "clearance_mae_mm": float(err.mean()) if len(err) else float("nan"),
        "clearance_p99_mm": float(np.percentile(err, 99)) if len(err) else float("nan"),
        "near_clearance_mae_mm": float(err[near].mean()) if near.any() else float("nan"),
        "near_clearance_p99_mm": float(np.percentile(err[near], 99))
        if near.any()
        else float("nan"),
        "missed_at_margin": float((true[kept] <= 0).mean()) if kept.any() else 0.0,
        "n_at_margin": int(kept.sum()),
        "margin_m": float(margin),
    }


def train_clearance_model(
    dataset: str | Path,
    out: str | Path,
    *,
    scene_name: str | None = None,
    arms: tuple[str, str] | None = None,
    n_basis: int = 32,
    max_points: int | None = None,
    calibration_fraction: float = 0.1,
    calibrate_target: float | None = 0.001,
    margin: float = DEFAULT_MARGIN,
    gamma: float = DEFAULT_GAMMA,
    n_jobs: int = 2,
    seed: int = 0,
    verbose: bool = True,
    geometry: str = "support",
) -> tuple[ClearanceFit, Path]:
    """Train, calibrate and export a clearance model from a dataset with a ``clearance``
    array (``dataset generate --clearance``); returns the fit and the written path."""
    from multiarm_sca.runtime.model_file import save_model
    from multiarm_sca.sampling import open_dataset
    from multiarm_sca.scene import load_scene

    ds = open_dataset(dataset)
    if not ds.has_clearance:
        raise TrainingDataError(
            f"dataset {dataset} has no clearance labels (generate it with --clearance)"
        )
    scene = load_scene(scene_name or ds.attrs["scene"])
    ds.check_scene(scene)
    if arms is None:
        if len(scene.arms) != 2:
            raise TrainingDataError("scenes with more than two arms need --pair")
        arms = (scene.arms[0].name, scene.arms[1].name)
    arms = (str(arms[0]), str(arms[1]))
    if ds.attrs.get("arm_pair") is not None:
        want = sorted(scene.arm_index(x) for x in arms)
        if list(ds.attrs["arm_pair"]) != want:
            raise TrainingDataError(f"dataset labels are for arm pair {ds.attrs['arm_pair']}")
    if not 0.0 < calibration_fraction < 1.0:
        raise TrainingDataError(
            f"calibration fraction must be in (0, 1), got {calibration_fraction}"
        )
    n = ds.n if max_points is None else min(ds.n, int(max_points))
    Q = np.asarray(ds.q[:n], dtype=float)
    clr = np.asarray(ds.clearance[:n], dtype=float)  # type: ignore[index]
    cap = float(ds.attrs["clearance_cap"])
    perm = np.random.default_rng(seed).permutation(n)
    n_cal = round(calibration_fraction * n)
    cal, train = perm[:n_cal], perm[n_cal:]
    fit = fit_clearance(
        scene,
        Q[train],
        arms,
        cap=cap,
        n_basis=n_basis,
        gamma=gamma,
        n_jobs=n_jobs,
        seed=seed,
        geometry=geometry,
    )
    mf = fit.model_file
    mf.margin = float(margin)
    model = ClearanceModel(scene, mf)
    pred = model.clearance_batch(Q[cal], calibrated=False)
    before = clearance_metrics(pred, clr[cal], margin)
    width = 0.0
    if geometry == "support":
        if calibrate_target:
            knots, offset, width = calibration_knots(pred, clr[cal], margin, calibrate_target)
            mf.calibration_knots = knots
        else:
            offset = 0.0
        mf.offset = offset
        assert mf.calibration_knots is not None
        calibrated = np.minimum(apply_knots(mf.calibration_knots, pred), cap)
    else:
        offset = (
            calibration_offset(pred, clr[cal], margin, calibrate_target)
            if calibrate_target
            else 0.0
        )
        mf.offset = offset
        calibrated = np.minimum(pred - offset, cap)
    after = clearance_metrics(calibrated, clr[cal], margin)
    fit.calibration = {
        "offset_m": offset,
        "blend_width_m": width,
        "target": calibrate_target,
        "before": before,
        "after": after,
    }
    mf.metadata.update(
        {
            "training": {
                "dataset": str(dataset),
                "rows_configurations": len(train),
                "rows_pairs": int(fit.n_rows),
                "n_basis_mean_per_pair": int(n_basis),
                "n_basis_total": int((mf.weights[:, : mf.n_basis] != 0).sum()),
                "rbf_gamma": float(gamma),
                "geometry": geometry,
                "seed": int(seed),
                "fit_seconds": fit.fit_seconds,
                "target_seconds": fit.target_seconds,
                "cpu_count": os.cpu_count(),
            },
            "calibration": fit.calibration,
        }
    )
    path = save_model(out, mf)
    return fit, path


@dataclass
class ClearanceReport:
    """Metrics of clearance models on datasets with exact clearance labels."""

    metrics: dict[str, dict[str, dict[str, Any]]]  # model -> dataset -> metrics
    values: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]  # model -> dataset -> (t, p)
    margins: dict[str, float]

    def table(self) -> str:
        """A text table: one row per (model, dataset)."""
        head = (
            f"{'model':<28} {'dataset':<28} {'n':>7} {'near n':>7} {'near MAE':>9} "
            f"{'near p99':>9} {'MAE':>7} {'p99':>7} {'missed@m':>9}"
        )
        lines = [head, "-" * len(head)]
        for model, per in self.metrics.items():
            for name, m in per.items():
                lines.append(
                    f"{Path(model).name:<28} {Path(name).name:<28} {m['n']:>7} {m['n_near']:>7} "
                    f"{m['near_clearance_mae_mm']:>9.2f} {m['near_clearance_p99_mm']:>9.2f} "
                    f"{m['clearance_mae_mm']:>7.2f} {m['clearance_p99_mm']:>7.2f} "
                    f"{m['missed_at_margin']:>9.5f}"
                )
        for model, per in self.metrics.items():
            for name, m in per.items():
                lines.append(
                    f"{Path(model).name} on {Path(name).name} without its offset "
                    f"{m['offset_mm']:.2f} mm: near MAE "
                    f"{m['uncalibrated_near_clearance_mae_mm']:.2f}"
                    f", near p99 {m['uncalibrated_near_clearance_p99_mm']:.2f}, missed@m "
                    f"{m['uncalibrated_missed_at_margin']:.5f}"
                )
        lines.append("(errors in mm; near: true clearance 0–50 mm; missed@m: in contact among")
        lines.append(" those predicted at or above the model's margin)")
        return "\n".join(lines)

    def plot(self, folder: str | Path) -> list[Path]:
        """``clearance_scatter[_<model>].png`` per model."""
        from multiarm_sca.learning.plots import plot_clearance_scatter

        out = []
        for model, sets in self.values.items():
            stem = "clearance_scatter" + ("" if len(self.values) == 1 else f"_{Path(model).stem}")
            named = {Path(k).name: v for k, v in sets.items()}
            out.append(
                plot_clearance_scatter(Path(folder) / f"{stem}.png", named, self.margins[model])
            )
        return out


def evaluate_clearance_models(
    models: list[str],
    datasets: list[str],
    scene_name: str | None = None,
    max_points: int | None = None,
) -> ClearanceReport:
    """d̂ of each model (the runtime's evaluator) against the stored exact clearance of each
    dataset: errors on the near-surface band and on all rows, missed_at_margin."""
    from multiarm_sca.runtime.clearance import load_clearance_model
    from multiarm_sca.sampling import open_dataset
    from multiarm_sca.scene import load_scene

    metrics: dict[str, dict[str, dict[str, Any]]] = {}
    values: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    margins: dict[str, float] = {}
    for mp in models:
        from multiarm_sca.runtime.model_file import read_any_model_file

        mf = read_any_model_file(mp)
        scene = load_scene(scene_name or mf.metadata.get("scene", "panda-pair"))
        model = load_clearance_model(mp, scene)
        margins[mp] = model.margin
        metrics[mp], values[mp] = {}, {}
        for dp in datasets:
            ds = open_dataset(dp)
            ds.check_scene(scene)
            if not ds.has_clearance:
                raise TrainingDataError(f"dataset {dp} has no clearance labels (--clearance)")
            n = ds.n if max_points is None else min(ds.n, int(max_points))
            true = np.minimum(np.asarray(ds.clearance[:n], dtype=float), model.cap)  # type: ignore[index]
            Q = np.asarray(ds.q[:n], dtype=float)
            pred = model.clearance_batch(Q)
            m = clearance_metrics(pred, true, model.margin)
            # the same without the calibration (the regression's own error)
            raw_pred = model.clearance_batch(Q, calibrated=False)
            raw = clearance_metrics(raw_pred, true, model.margin)
            for key in ("near_clearance_mae_mm", "near_clearance_p99_mm", "missed_at_margin"):
                m[f"uncalibrated_{key}"] = raw[key]
            m["offset_mm"] = 1e3 * model.offset
            metrics[mp][dp] = m
            values[mp][dp] = (true, pred)
    return ClearanceReport(metrics, values, margins)
