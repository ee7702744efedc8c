"""The learned inter-arm clearance d̂(q) of one arm pair [m] and its exact joint gradient.

The model (stored as in :mod:`multiarm_sca.runtime.clearance_file`) composes per-body-pair
functions: for each pair k = (i, j) of bodies of the two arms, a capsule distance c_k plus a
learned residual r_k of the pose of body j in the frame of body i, and d̂ is the minimum over
the pairs, minus the calibration offset, clipped at the cap D.

Evaluation (one configuration): forward kinematics; a bounding-sphere bound s_k of each
capsule pair, so that only pairs with ``s_k + r_lo,k < D`` are looked at; capsule distances of
those; residuals only of the pairs that can still be the minimum (``c_k + r_lo,k`` at most the
smallest ``c_k + r_hi,k``; the residual is clipped to ``[r_lo, r_hi]``); the minimum. The
gradient is that of the minimising pair (a hard minimum: exact wherever one pair is the
minimum and its capsules' closest points are unique)::

    ∂c_k/∂q = nᵀ (J_j(w_j) − J_i(w_i))        (w: closest points, n = unit(w_j − w_i))
    ∂x_l/∂q = R_iᵀ (J_j(P_l) − J_i(P_l))                     (P_l: key point l of body j)
    ∂d̂/∂q  = ∂c_k/∂q + Σ ∂r_k/∂x · ∂x/∂q

with J_b(p) = J_v − [p]× J_ω of Pinocchio's world joint Jacobians, restricted to the joints
that move body b. Above the cap (no pair near) the gradient is zero.

Support geometry (files with hull points, see :mod:`multiarm_sca.runtime.clearance_file`):
the geometric term of a pair is the support gap g_k of the two bodies' hulls, searched from
the direction of the two bodies' centres (:mod:`multiarm_sca.runtime.support_gap`), the residual
input's last entry is g_k, and ∂g_k/∂q is the exact gradient of the search's result given in
:mod:`~multiarm_sca.runtime.support_gap` (support vertices a*, b*, and the dependence of the
chosen direction on the centres' direction). The pruning adds one step: capsule distances
of the pairs that can be the minimum by their spheres, support gaps of those that still can
by their capsules (``c_k + (g − c)_lo,k``), residuals of those that still can by their gaps.
The calibration is a monotone piecewise-linear map of the minimum (its slope multiplies the
gradient).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from multiarm_sca.runtime.clearance_file import N_INPUTS, ClearanceModelFile, to_arrays
from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.file_checks import check_scene_identity
from multiarm_sca.runtime.support_gap import direction_jacobian, support_gap
from multiarm_sca.scene import Scene
from multiarm_sca.scene.bodies import joint_placements

_EPS = 1e-12


def _unit(x: np.ndarray) -> np.ndarray:
    """x clamped to [0, 1] (cheaper than np.clip on small arrays)."""
    return np.minimum(np.maximum(x, 0.0), 1.0)


def segment_closest(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest-point parameters ``(s, t)`` in [0, 1] of segment pairs ``a0 + s (a1 − a0)``
    and ``b0 + t (b1 − b0)`` (arrays (..., 3)), clamped (Ericson's method)."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    den = a * e - b * b
    s = np.where(den > _EPS, _unit((b * f - c * e) / np.maximum(den, _EPS)), 0.0)
    t = _unit((b * s + f) / np.maximum(e, _EPS))
    s = _unit((b * t - c) / np.maximum(a, _EPS))
    return s, t


class ClearanceModel:
    """d̂(q) of one arm pair [m] (see the module docstring).

    Build it with :func:`multiarm_sca.runtime.load_model` (from a file) or
    :meth:`from_model_file`. Not thread-safe (owns Pinocchio data).

    Attributes:
        scene, model_file, path: the scene, the model content, the file it came from.
        arms, pair: names and indices of the two arms.
        cap, offset, margin: clip value D, calibration offset and the margin the offset was
            calibrated for [m].
        n_pairs, n_basis: body pairs and basis functions per pair.
    """

    kind = "clearance"

    def __init__(
        self,
        scene: Scene,
        model_file: ClearanceModelFile,
        path: str | Path | None = None,
        native: bool | None = None,
        envelope: bool = False,
    ):
        mf = model_file
        #: support geometry: ∇ of the support gap at the chosen direction only (Danskin's
        #: envelope gradient, without the direction search's dependence on the centres'
        #: direction; not the exact derivative of d̂, numpy path only)
        self.envelope = bool(envelope)
        self.scene = scene
        self.model_file = mf
        self.path = None if path is None else Path(path)
        self.arms = (str(mf.arms[0]), str(mf.arms[1]))
        _check_scene(scene, mf, self.path)
        idx = sorted(scene.arm_index(a) for a in self.arms)
        self.pair = (idx[0], idx[1])
        self.cap, self.offset, self.margin = float(mf.cap), float(mf.offset), float(mf.margin)
        self.n_pairs, self.n_basis = mf.n_pairs, mf.n_basis
        model = scene.model
        self._model, self._data = model, model.createData()
        self._views = joint_placements(model, self._data)
        self._joint = np.asarray(mf.body_joint, dtype=np.intp)
        self._seg = np.asarray(mf.body_segments, dtype=float)
        self._rad = np.asarray(mf.body_radius, dtype=float)
        self._pts = np.asarray(mf.body_points, dtype=float)
        self._centre = self._seg.mean(axis=1)
        half = 0.5 * np.linalg.norm(self._seg[:, 1] - self._seg[:, 0], axis=1)
        self._sphere = half + self._rad
        pairs = np.asarray(mf.pairs, dtype=np.intp)
        self._pi, self._pj = pairs[:, 0], pairs[:, 1]
        self._rr = self._rad[self._pi] + self._rad[self._pj]
        self._reach = self._sphere[self._pi] + self._sphere[self._pj]
        self._mean = np.asarray(mf.input_mean, dtype=float)
        self._inv_scale = 1.0 / np.asarray(mf.input_scale, dtype=float)
        self._centres = np.asarray(mf.centres, dtype=float)
        self._W = np.asarray(mf.weights, dtype=float)
        self._lo = np.asarray(mf.residual_bounds, dtype=float)[:, 0]
        self._hi = np.asarray(mf.residual_bounds, dtype=float)[:, 1]
        self._gamma = float(mf.rbf_gamma)
        self._M = mf.n_basis
        # supports: which velocity indices move each body (scene joints in Pinocchio order)
        self._mask = np.zeros((len(self._joint), model.nv))
        for b, jid in enumerate(self._joint.tolist()):
            for s in model.supports[jid]:
                if s > 0:
                    jm = model.joints[s]
                    self._mask[b, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self._perm = None if scene.order.identity else scene.order.perm
        # −[p]× = Σ_c p_c G_c (Levi-Civita): P @ G reshaped to (3n, 3) stacks −[p_k]×
        G = np.zeros((3, 3, 3))
        for c, a, b in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            G[c, a, b], G[c, b, a] = 1.0, -1.0
        self._G = G.reshape(3, 9)
        self._check_q = scene.limits.check
        P = len(self._pi)
        self._hull: np.ndarray | None = None
        if mf.geometry == "support":
            self._hull = np.asarray(mf.hull_points, dtype=float)
            self._cones = np.asarray(mf.search_cones, dtype=float)
            sb = np.asarray(mf.support_bounds, dtype=float)
            self._slo, self._shi = sb[:, 0], sb[:, 1]
            knots = np.asarray(mf.calibration_knots, dtype=float)
        else:  # capsule geometry: a constant offset
            self._slo = self._shi = np.zeros(P)
            knots = np.array([[0.0, -self.offset], [1.0, 1.0 - self.offset]])
        self._kx, self._ky = knots[:, 0].copy(), knots[:, 1].copy()
        self._kslope = np.diff(self._ky) / np.diff(self._kx)
        #: raw minimum at which the calibrated value reaches the cap
        self._cap_raw = self._uncalibrate(self.cap)
        self._lo_all = self._slo + self._lo
        self._hi_all = self._shi + self._hi
        self._native = self._native_evaluator(native)

    def _native_evaluator(self, native: bool | None) -> Any:
        """The compiled evaluator of this model (support geometry), or None: the numpy path.
        ``native`` as for Γ models (:func:`multiarm_sca.runtime.native.wanted`)."""
        from multiarm_sca.runtime import native as nat

        if self.envelope and native:
            raise ValueError("the compiled clearance evaluator gives the exact gradient only")
        if not nat.wanted(native) or self.envelope:
            return None
        mod = nat.module() if nat.available() else None  # (native=True without it: raised)
        if mod is None or not hasattr(mod, "ClearanceEvaluator"):
            if native:
                raise ImportError("the compiled evaluator has no clearance evaluator: rebuild cpp/")
            return None
        if self._hull is None:
            if native:
                raise ValueError("the compiled clearance evaluator needs the support geometry")
            return None
        mf = self.model_file
        c = np.ascontiguousarray
        return mod.ClearanceEvaluator(
            c(self._seg),
            c(self._rad),
            c(self._pts),
            c(self._hull),
            c(self._mask),
            c(np.asarray(mf.pairs, dtype=np.int64)),
            c(self._centres),
            c(self._W),
            c(self._mean),
            c(np.asarray(mf.input_scale, dtype=float)),
            c(np.asarray(mf.residual_bounds, dtype=float)),
            c(np.asarray(mf.support_bounds, dtype=float)),
            c(self._cones),
            c(np.stack([self._kx, self._ky], axis=1)),
            self._gamma,
            self.cap,
            self._cap_raw,
        )

    @property
    def native(self) -> bool:
        """Whether single configurations are evaluated by the compiled evaluator."""
        return self._native is not None

    # ------------------------------------------------------------------ calibration
    def calibrate(self, raw: float) -> tuple[float, float]:
        """The calibrated value of a raw minimum [m] and the map's slope there."""
        kx, ky = self._kx, self._ky
        if raw <= kx[0]:
            return raw - kx[0] + ky[0], 1.0
        if raw >= kx[-1]:
            return raw - kx[-1] + ky[-1], 1.0
        s = int(np.searchsorted(kx, raw, side="right")) - 1
        return float(ky[s] + self._kslope[s] * (raw - kx[s])), float(self._kslope[s])

    def _uncalibrate(self, value: float) -> float:
        kx, ky = self._kx, self._ky
        if value <= ky[0]:
            return value - ky[0] + kx[0]
        if value >= ky[-1]:
            return value - ky[-1] + kx[-1]
        return float(np.interp(value, ky, kx))

    @classmethod
    def from_model_file(cls, scene: Scene, model_file: ClearanceModelFile) -> ClearanceModel:
        """Build from a :class:`ClearanceModelFile` in memory (validated like a file)."""
        to_arrays(model_file)
        return cls(scene, model_file)

    # ------------------------------------------------------------------ pieces
    def _placements(self, q: np.ndarray, jacobians: bool) -> tuple[np.ndarray, np.ndarray]:
        qp = self.scene.to_pinocchio(q)
        if jacobians:
            pin.computeJointJacobians(self._model, self._data, qp)
        else:
            pin.forwardKinematics(self._model, self._data, qp)
        if self._views is not None:
            R, t = self._views
            return R[self._joint], t[self._joint]
        oMi = self._data.oMi
        return (
            np.array([oMi[j].rotation for j in self._joint]),
            np.array([oMi[j].translation for j in self._joint]),
        )

    def _residual(self, k: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (n,) and ∂r/∂x (n, 13) of pairs k at inputs x (n, 13)."""
        z = (x - self._mean[k]) * self._inv_scale[k]
        diff = z[:, None, :] - self._centres[k]  # (n, M, 13)
        kern = np.exp(-self._gamma * np.einsum("nmd,nmd->nm", diff, diff))
        W = self._W[k]
        wk = W[:, : self._M] * kern
        raw = wk.sum(axis=1) + np.einsum("nd,nd->n", W[:, self._M : -1], z) + W[:, -1]
        gz = -2.0 * self._gamma * np.einsum("nm,nmd->nd", wk, diff) + W[:, self._M : -1]
        inside = (raw > self._lo[k]) & (raw < self._hi[k])
        gz *= inside[:, None]
        return np.minimum(np.maximum(raw, self._lo[k]), self._hi[k]), gz * self._inv_scale[k]

    def _evaluate(
        self, q: np.ndarray, grad: bool, calibrated: bool = True
    ) -> tuple[float, np.ndarray | None]:
        R, t = self._placements(q, grad)
        if self._native is not None:
            R, t = np.ascontiguousarray(R), np.ascontiguousarray(t)
            if not grad:
                return float(self._native.clearance(R, t, calibrated)), None
            out = np.empty(self._model.nv)
            value = float(self._native.clearance_and_grad(R, t, self._data.J, out))
            return value, (out if self._perm is None else out[self._perm])
        return self._evaluate_numpy(R, t, grad, calibrated)

    def _evaluate_numpy(
        self,
        R: np.ndarray,
        t: np.ndarray,
        grad: bool,
        calibrated: bool,
        window: float | None = None,
    ) -> Any:
        """d̂ (and ∇d̂); with ``window`` [m]: the list of ``(d_k, ∇d_k)`` of every pair within
        ``window`` of the minimum (calibrated each, below the cap), nearest first."""
        W = 0.0 if window is None else float(window)
        centre = np.einsum("bij,bj->bi", R, self._centre) + t
        pi, pj = self._pi, self._pj
        dc = centre[pi] - centre[pj]
        dist = np.sqrt(np.einsum("ni,ni->n", dc, dc))
        cap_raw = self._cap_raw if calibrated else self.cap
        # lower bound of each pair's value (spheres), upper bound (capsule distance ≤ the
        # distance of the segment midpoints minus the radii): only pairs whose lower bound is
        # below every upper bound and the cap can be the minimum
        lower = dist - self._reach + self._lo_all
        best_upper = min(float(np.min(dist - self._rr + self._hi_all)), cap_raw) + W
        cand = np.flatnonzero(lower <= best_upper)
        if cand.size == 0:
            return self.cap, (np.zeros(self.scene.n_active) if grad else None)
        i, j = pi[cand], pj[cand]
        ij = np.concatenate([i, j])
        seg = np.einsum("nij,nkj->nki", R[ij], self._seg[ij]) + t[ij][:, None]
        si, sj = seg[: len(cand)], seg[len(cand) :]
        s, tt = segment_closest(si[:, 0], si[:, 1], sj[:, 0], sj[:, 1])
        wi = si[:, 0] + s[:, None] * (si[:, 1] - si[:, 0])
        wj = sj[:, 0] + tt[:, None] * (sj[:, 1] - sj[:, 0])
        dw = wj - wi
        gap = np.sqrt(np.einsum("ni,ni->n", dw, dw))
        cap_d = gap - self._rr[cand]
        A = B = ia = ib = u = chosen = None  # support geometry only
        if self._hull is None:
            geo, k_of = cap_d, cand
        else:
            upper = min(float(np.min(cap_d + self._hi_all[cand])), cap_raw) + W
            keep = np.flatnonzero(cap_d + self._lo_all[cand] <= upper)
            k_of = cand[keep]
            if k_of.size == 0:
                return self.cap, (np.zeros(self.scene.n_active) if grad else None)
            bi, bj = pi[k_of], pj[k_of]
            u0 = -dc[k_of] / np.maximum(dist[k_of], _EPS)[:, None]  # centre of i to centre of j
            u0[dist[k_of] <= _EPS] = (0.0, 0.0, 1.0)  # coincident centres: a fixed start
            A = np.einsum("nij,nkj->nki", R[bi], self._hull[bi]) + t[bi][:, None]
            B = np.einsum("nij,nkj->nki", R[bj], self._hull[bj]) + t[bj][:, None]
            if len(k_of) > 1:
                # the gap along the start direction is a lower bound of the searched one,
                # and the distance of its two support points an upper bound of the hulls'
                rows = np.arange(len(k_of))
                pa = np.einsum("nvd,nd->nv", A, u0)
                pb = np.einsum("nvd,nd->nv", B, u0)
                ia0, ib0 = np.argmax(pa, axis=1), np.argmin(pb, axis=1)
                g0 = pb[rows, ib0] - pa[rows, ia0]
                sp = B[rows, ib0] - A[rows, ia0]
                top = np.sqrt(np.einsum("ni,ni->n", sp, sp)) + self._hi[k_of]
                bound = min(float(np.min(top)), cap_raw) + W
                sel = np.flatnonzero(g0 + self._lo[k_of] <= bound)
                if sel.size == 0:
                    return self.cap, (np.zeros(self.scene.n_active) if grad else None)
                k_of, A, B, u0 = k_of[sel], A[sel], B[sel], u0[sel]
            geo, u, ia, ib, chosen = support_gap(A, B, u0, self._cones)
        upper = float(np.min(geo + self._hi[k_of])) + W
        live = np.flatnonzero(geo + self._lo[k_of] <= upper)
        k = k_of[live]
        bi, bj = pi[k], pj[k]
        Pj = np.einsum("nij,nkj->nki", R[bj], self._pts[bj]) + t[bj][:, None]  # (n, 4, 3)
        xloc = np.einsum("nki,nij->nkj", Pj - t[bi][:, None], R[bi])  # R_iᵀ(P − t_i)
        x = np.concatenate([xloc.reshape(len(k), 12), geo[live, None]], axis=1)
        r, gx = self._residual(k, x)
        d = geo[live] + r
        parts = (live, bi, bj, wi, wj, dw, gap, A, B, ia, ib, u, chosen, centre, Pj, R, gx)
        if window is not None:
            pair_rows = []
            for a in np.argsort(d, kind="stable").tolist():
                v, sl = self.calibrate(float(d[a]))
                if d[a] > float(d.min()) + W or v >= self.cap:
                    break
                pair_rows.append((v, sl * self._pair_gradient(a, *parts)))
            return pair_rows
        m = int(np.argmin(d))
        raw = float(d[m])
        value, slope = self.calibrate(raw) if calibrated else (raw, 1.0)
        if value >= self.cap:
            return self.cap, (np.zeros(self.scene.n_active) if grad else None)
        if not grad:
            return value, None
        g = self._pair_gradient(m, *parts)
        return value, (g * slope if slope != 1.0 else g)

    def _pair_gradient(
        self, m, live, bi, bj, wi, wj, dw, gap, A, B, ia, ib, u, chosen, centre, Pj, R, gx
    ) -> np.ndarray:
        """∇(g_k + r_k) of the live pair at position m (scene order)."""
        c = live[m]
        b_i, b_j = int(bi[m]), int(bj[m])
        extra = None
        if self._hull is None:
            wa, wb, n = wi[c], wj[c], dw[c] / max(gap[c], _EPS)
        else:
            wa, wb, n = A[c, ia[c]], B[c, ib[c]], u[c]
            if not self.envelope:
                # the search direction's dependence on the centres' direction p = c_j − c_i
                _, Jdir = direction_jacobian(centre[b_j] - centre[b_i], self._cones, chosen[:, c])
                extra = (centre[b_i], centre[b_j], Jdir.T @ (wb - wa))
        return self._gradient(b_i, b_j, wa, wb, n, Pj[m], R[b_i], gx[m], extra)

    def _point_jacobians(self, P: np.ndarray, body: int) -> np.ndarray:
        """(n, 3, nv) Jacobians of world points P (n, 3) moving with ``body``."""
        J = self._data.J
        n = len(P)
        # J_p = J_v − [p]× J_ω
        Jp = ((P @ self._G).reshape(3 * n, 3) @ J[3:]).reshape(n, 3, -1)
        Jp += J[:3]
        Jp *= self._mask[body]
        return Jp

    def _gradient(
        self,
        bi: int,
        bj: int,
        wi: np.ndarray,
        wj: np.ndarray,
        n: np.ndarray,
        Pj: np.ndarray,
        Ri: np.ndarray,
        gx: np.ndarray,
        extra: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """∇ of ``geo + r`` of pair (bi, bj): the geometric term's gradient ``nᵀ(J_j(wj) −
        J_i(wi))`` (witness or support points wi, wj, direction n), plus ``vᵀ(J_j(c_j) −
        J_i(c_i))`` for ``extra = (c_i, c_j, v)`` (the support search's direction), and the
        residual's."""
        gc = 1.0 + gx[12]  # ∂d/∂c (c is also an input of the residual)
        if extra is None:
            pts_i = np.vstack([wi[None], Pj])
            pts_j = np.vstack([wj[None], Pj])
        else:
            pts_i = np.vstack([wi[None], Pj, extra[0][None]])
            pts_j = np.vstack([wj[None], Pj, extra[1][None]])
        Ji = self._point_jacobians(pts_i, bi)
        Jj = self._point_jacobians(pts_j, bj)
        g = gc * (n @ (Jj[0] - Ji[0]))
        if extra is not None:
            g += gc * (extra[2] @ (Jj[5] - Ji[5]))
        gxi = gx[:12].reshape(4, 3) @ Ri.T  # (R_i ∂r/∂x_l) per key point, world axes
        g += np.einsum("ki,kiv->v", gxi, Jj[1:5] - Ji[1:5])
        if self._perm is not None:
            g = g[self._perm]
        return g

    # ------------------------------------------------------------------ API
    def clearance(self, q: np.ndarray) -> float:
        """d̂(q) [m] for a full scene joint vector q (n_active,) [rad or m] (checked)."""
        return self._evaluate(self._check_q(q), grad=False)[0]

    def clearance_and_grad(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """(d̂(q) [m], ∇d̂(q) (n_active,) [m/rad or m/m]), scene order; zero on the joints of
        arms the model does not cover and above the cap."""
        value, g = self._evaluate(self._check_q(q), grad=True)
        assert g is not None
        return value, g

    def pair_clearances(self, q: np.ndarray, window: float) -> list[tuple[float, np.ndarray]]:
        """``(d̂_k [m], ∇d̂_k (n_active,))`` of every body pair whose value is within
        ``window`` [m] of the minimum and below the cap, nearest first (each calibrated like
        d̂; the first is ``clearance_and_grad(q)``): rows for a controller that constrains
        every near pair, as the near field does (numpy path)."""
        if not (np.isfinite(window) and window >= 0.0):
            raise ValueError(f"window must be a distance >= 0 [m], got {window}")
        R, t = self._placements(self._check_q(q), True)
        out = self._evaluate_numpy(R, t, True, True, window)
        return [] if isinstance(out, tuple) else list(out)  # a tuple: no pair below the cap

    def clearance_batch(self, Q: np.ndarray, calibrated: bool = True) -> np.ndarray:
        """d̂ of a batch (N, n_active) -> (N,) [m] (checked); ``calibrated=False``: the raw
        minimum over the pairs, clipped at the cap (before the calibration)."""
        Q = self.scene.check_batch(Q)
        return np.array([self._evaluate(q, grad=False, calibrated=calibrated)[0] for q in Q])

    def __repr__(self) -> str:
        return (
            f"ClearanceModel(arms={self.arms}, n_pairs={self.n_pairs}, n_basis={self.n_basis}, "
            f"cap={self.cap}, offset={self.offset:.4g}, geometry={self.model_file.geometry!r}, "
            f"scene={self.scene.name!r})"
        )


def _check_scene(scene: Scene, mf: ClearanceModelFile, path: Path | None) -> None:
    def fail(problem: str) -> None:
        raise ModelFormatError(path, problem)

    check_scene_identity(scene, mf.scene_fingerprint, mf.arms, path)
    if np.any(np.asarray(mf.body_joint) >= scene.model.njoints):
        fail(f"'body_joint' names joints beyond the {scene.model.njoints} of scene '{scene.name}'")
    if np.shape(mf.centres)[2] != N_INPUTS:
        fail(f"'centres' must have {N_INPUTS} inputs")
    if mf.hull_points is not None and np.shape(mf.hull_points)[0] != np.shape(mf.body_joint)[0]:
        fail("'hull_points' must have one vertex set per body")


def load_clearance_model(path: str | Path, scene: Scene) -> ClearanceModel:
    """Read a clearance model file and check it against ``scene`` (what
    :func:`~multiarm_sca.runtime.load_model` does for this kind, typed); a Γ file is refused.

    Raises:
        ModelFormatError: naming the file and the problem.
    """
    from multiarm_sca.runtime.model_file import read_any_model_file

    mf = read_any_model_file(path)
    if not isinstance(mf, ClearanceModelFile):
        raise ModelFormatError(path, "is a Γ model, not a clearance model")
    return ClearanceModel(scene, mf, path)
