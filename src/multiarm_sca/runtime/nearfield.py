"""The exact near field: distances between the arms' convex hulls near contact, with gradients.

Geometry. Every collision geometry of the scene is replaced by the convex hull of its mesh
(coal ``Convex``, built once; on the Panda the hulls lie within about 0.04 mm of the meshes
near contact). The distance of two convex bodies is exact (GJK; EPA gives the signed
penetration depth when they overlap) and costs a few microseconds.

Broad phase. Each hull has a bounding sphere (centre ``c`` in its geometry frame, radius
``r``). After one forward-kinematics pass the world centres of all spheres are computed at
once from one strided view of Pinocchio's geometry placements, and every checked pair's lower
bound ``β_ij = ‖c_i − c_j‖ − r_i − r_j ≤ d_ij`` in one numpy expression. Only the pairs with
``β_ij < activation`` get an exact distance; when no pair is that close the near field costs
only the broad phase.

Gradient. For a pair (A, B) with witness points ``p_A``, ``p_B`` (world) and the unit normal
``n`` from A to B (``p_B − p_A = d·n``), the distance is differentiable where the witness
points are unique, with

    ∂d/∂q = nᵀ (J_{p_B} − J_{p_A}),

``J_p = J_v − [p]× J_ω`` the Jacobian of the point p moving with its body (from Pinocchio's
world-frame joint Jacobians, restricted to the joints supporting that body). Row by row this
is ``(nᵀJ_v + (p × n)ᵀ J_ω)`` over the supporting joints: one (6,) wrench times ``data.J``.

Units: metres and radians; gradients in m/rad, scene joint order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from multiarm_sca.scene import Scene

#: default activation distance [m]: pairs whose broad-phase bound is below get exact distances
ACTIVATION = 0.03
#: default number of constraint rows the near field may fill per step (the closest pairs)
MAX_ROWS = 16


@dataclass
class NearFieldState:
    """The near field at one configuration (buffers reused by the next evaluation).

    Attributes:
        count: number of exact pairs computed (rows ``[:count]`` are valid).
        overflow: active pairs beyond the row capacity (their rows were dropped, farthest
            first; 0 in normal operation).
        distance: (max_rows,) exact signed distances [m] (negative: penetration depth).
        grad: (max_rows, n_active) ∂d/∂q [m/rad], scene order.
        pair: (max_rows,) indices into ``scene.collision_pairs``.
        arm_pair: (max_rows,) index into ``scene.arm_pairs`` of each row.
    """

    count: int
    overflow: int
    distance: np.ndarray
    grad: np.ndarray
    pair: np.ndarray
    arm_pair: np.ndarray

    @property
    def min_distance(self) -> float:
        """Smallest exact distance [m] of the computed pairs (inf if none)."""
        return float(self.distance[: self.count].min()) if self.count else math.inf


class NearField:
    """Exact hull distances and their gradients for the geometry pairs of a scene that are
    within ``activation`` by the bounding-sphere bound.

    Args:
        scene: the scene (its geometry is not modified: the hulls live in a copy).
        activation: broad-phase bound [m] under which a pair's exact distance is computed.
        arm_pairs: restrict to these arm pairs (indices into ``scene.arm_pairs`` or
            ``(a, b)`` arm-index tuples); default every arm pair.
        max_rows: most pairs returned per evaluation (the closest by bound).

    Not thread-safe (owns Pinocchio data): one per thread.
    """

    def __init__(
        self,
        scene: Scene,
        activation: float = ACTIVATION,
        arm_pairs=None,
        max_rows: int = MAX_ROWS,
    ):
        if not (math.isfinite(activation) and activation > 0):
            raise ValueError(f"activation must be a distance > 0 [m], got {activation}")
        if int(max_rows) < 1:
            raise ValueError(f"max_rows must be ≥ 1, got {max_rows}")
        self.scene = scene
        self.activation = float(activation)
        self.max_rows = int(max_rows)
        model = scene.model
        self.model = model
        self.data = model.createData()
        self.geom_model = gm = scene.geom_model.copy()
        centres, radii, ends, cap_r = [], [], [], []
        for g in gm.geometryObjects:
            geo = g.geometry
            if hasattr(geo, "buildConvexHull"):
                geo = geo.clone()
                geo.buildConvexHull(True, "Qt")
                g.geometry = geo.convex
            pts = _vertices(g.geometry)
            if pts is None:  # a primitive: the corners of its local AABB
                g.geometry.computeLocalAABB()
                lo = np.asarray(g.geometry.aabb_local.min_, dtype=float)
                hi = np.asarray(g.geometry.aabb_local.max_, dtype=float)
                pts = np.array([[(lo, hi)[(k >> i) & 1][i] for i in range(3)] for k in range(8)])
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            centres.append(c)
            radii.append(float(np.linalg.norm(pts - c, axis=1).max()))
            e, r = bounding_capsule(pts)
            ends.append(e)
            cap_r.append(r)
        self.geom_data = gm.createData()
        for req in self.geom_data.distanceRequests:
            req.enable_signed_distance = True
        self._centres = np.asarray(centres)  # (n_geom, 3), geometry frames
        self._radii = np.asarray(radii)
        self._ends = np.asarray(ends).reshape(-1, 3)  # (2 n_geom, 3): capsule axis endpoints
        self._cap_r = np.asarray(cap_r)
        # which arm pairs
        all_pairs = list(scene.arm_pairs)
        if arm_pairs is None:
            chosen = list(range(len(all_pairs)))
        else:
            chosen = []
            for p in arm_pairs:
                if isinstance(p, (int, np.integer)):
                    if not 0 <= int(p) < len(all_pairs):
                        raise ValueError(f"arm pair index {p} not in 0..{len(all_pairs) - 1}")
                    chosen.append(int(p))
                else:
                    key = tuple(sorted(int(a) for a in p))
                    if key not in all_pairs:
                        raise ValueError(f"arm pair {p} is not an arm pair of '{scene.name}'")
                    chosen.append(all_pairs.index(key))
        self.arm_pair_indices = tuple(chosen)
        pair_idx, pair_arm = [], []
        for ap in chosen:
            idx = scene.pair_collision_indices[all_pairs[ap]]
            pair_idx.extend(int(k) for k in idx)
            pair_arm.extend([ap] * len(idx))
        self._pairs = np.asarray(pair_idx, dtype=np.intp)  # indices into collision_pairs
        self.pairs = self._pairs
        self._pair_arm = np.asarray(pair_arm, dtype=np.intp)
        cp = np.asarray(scene.collision_pairs, dtype=np.intp)[self._pairs]
        self._gi, self._gj = cp[:, 0], cp[:, 1]
        self._reach = self._radii[self._gi] + self._radii[self._gj] + self.activation
        self._cap_reach = self._cap_r[self._gi] + self._cap_r[self._gj] + self.activation
        # pinocchio's pair index of each checked pair (same order as scene.collision_pairs)
        self._pin_pair = self._pairs
        # supporting joints of each geometry's body, pinocchio velocity order
        nv = model.nv
        support = np.zeros((len(gm.geometryObjects), nv))
        for k, g in enumerate(gm.geometryObjects):
            for s in model.supports[g.parentJoint]:
                if s > 0:
                    j = model.joints[s]
                    support[k, j.idx_v : j.idx_v + j.nv] = 1.0
        self._support = support
        self._placements = _placement_view(model, self.data, gm, self.geom_data)
        n = scene.n_active
        self.state = NearFieldState(
            count=0,
            overflow=0,
            distance=np.zeros(self.max_rows),
            grad=np.zeros((self.max_rows, n)),
            pair=np.zeros(self.max_rows, dtype=np.intp),
            arm_pair=np.zeros(self.max_rows, dtype=np.intp),
        )
        self._pa = np.zeros((self.max_rows, 3))
        self._pb = np.zeros((self.max_rows, 3))
        self._nr = np.zeros((self.max_rows, 3))
        self._w = np.zeros((self.max_rows, 6))
        self.exact_calls = 0  # exact pair distances computed so far

    # ------------------------------------------------------------------ evaluation
    def bounds(self) -> np.ndarray:
        """Broad-phase lower bounds β [m] of every checked pair (order of ``pairs``) at the
        configuration of the last evaluation."""
        E = self._world_points(self._ends).reshape(-1, 2, 3)
        dist = segment_distances(E[self._gi], E[self._gj])
        return dist - (self._cap_reach - self.activation)

    def _world_points(self, local: np.ndarray) -> np.ndarray:
        """World positions of points given in the geometry frames: (m·n_geom, 3) rows, m per
        geometry in order (m = len(local) // n_geom)."""
        ng = len(self._centres)
        m = len(local) // ng
        view = self._placements
        if view is None:
            oMg = self.geom_data.oMg
            return np.array(
                [oMg[k // m].rotation @ p + oMg[k // m].translation for k, p in enumerate(local)]
            )
        R = view[:, :9].reshape(-1, 1, 3, 3)  # column-major: R[k][j, i] = R_k[i, j]
        P = local.reshape(ng, m, 3)
        return (np.einsum("kmji,kmj->kmi", R, P) + view[:, None, 9:]).reshape(-1, 3)

    def evaluate_from_data(self, data) -> NearFieldState:
        """The near field after a ``computeJointJacobians`` pass on ``data`` (a Data of the
        scene's model: the joint placements ``oMi`` and world joint Jacobians ``J`` are read
        from it). Returns the reused :class:`NearFieldState`."""
        pin.updateGeometryPlacements(self.model, data, self.geom_model, self.geom_data)
        C = self._world_points(self._centres)
        diff = C[self._gi] - C[self._gj]
        slack = np.einsum("ij,ij->i", diff, diff) - self._reach**2  # < 0: sphere bound < act.
        active = np.flatnonzero(slack < 0.0)
        st = self.state
        st.overflow = 0
        if active.size:  # second stage: the capsule bound of the sphere-active pairs
            E = self._world_points(self._ends).reshape(-1, 2, 3)
            beta = segment_distances(E[self._gi[active]], E[self._gj[active]])
            beta -= self._cap_reach[active]
            close = beta < 0.0
            active, beta = active[close], beta[close]
        if active.size > self.max_rows:  # keep the closest by bound
            keep = np.argsort(beta)[: self.max_rows]
            st.overflow = int(active.size - self.max_rows)
            active = np.sort(active[keep])
        st.count = int(active.size)
        if not active.size:
            return st
        rows = active.size
        PA, PB, NR, D = self._pa, self._pb, self._nr, st.distance
        gm, gd = self.geom_model, self.geom_data
        pin_pair = self._pin_pair
        for row, k in enumerate(active.tolist()):
            res = pin.computeDistance(gm, gd, int(pin_pair[k]))
            D[row] = res.min_distance
            PA[row] = res.getNearestPoint1()
            PB[row] = res.getNearestPoint2()
            NR[row] = res.normal
        st.pair[:rows] = self._pairs[active]
        st.arm_pair[:rows] = self._pair_arm[active]
        pa, pb, d = PA[:rows], PB[:rows], D[:rows]
        # unit normal from A to B: (p_B − p_A)/d, coal's normal where the points coincide
        n = pb - pa
        norm = np.sqrt(np.einsum("ij,ij->i", n, n))
        ok = norm > 1e-9
        n[ok] /= np.where(d[ok] < 0.0, -norm[ok], norm[ok])[:, None]
        n[~ok] = NR[:rows][~ok]
        # ∂d/∂q = nᵀ(J_pB − J_pA), nᵀJ_p = nᵀJ_v + (p × n)ᵀJ_ω on the body's supporting joints
        W = self._w[:rows]
        W[:, :3] = n
        _cross(pb, n, W[:, 3:])
        gb = (W @ data.J) * self._support[self._gj[active]]
        _cross(pa, n, W[:, 3:])
        gb -= (W @ data.J) * self._support[self._gi[active]]
        order = self.scene.order
        st.grad[:rows] = gb if order.identity else gb[:, order.perm]
        self.exact_calls += st.count
        return st

    def evaluate(self, q: np.ndarray) -> NearFieldState:
        """The near field at q (scene order, unchecked): one FK pass with joint Jacobians on
        the near field's own data, then :meth:`evaluate_from_data`."""
        pin.computeJointJacobians(self.model, self.data, self.scene.to_pinocchio(q))
        return self.evaluate_from_data(self.data)

    def clearance_and_grad(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """The smallest exact hull distance [m] over the active pairs and its gradient (scene
        order, m/rad); ``(inf, zeros)`` when no pair is within the activation distance."""
        st = self.evaluate(q)
        if not st.count:
            return math.inf, np.zeros(self.scene.n_active)
        i = int(np.argmin(st.distance[: st.count]))
        return float(st.distance[i]), st.grad[i].copy()


def bounding_capsule(points: np.ndarray) -> tuple[np.ndarray, float]:
    """A capsule (axis endpoints (2, 3), radius [m]) containing ``points`` (k, 3), hence their
    convex hull (a capsule is convex): the axis is the principal direction, the radius the
    largest distance of a point to the axis segment, the segment trimmed to the smallest
    capsule volume over a few trims."""
    c = points.mean(axis=0)
    X = points - c
    _, _, vt = np.linalg.svd(X, full_matrices=False)
    axis = vt[0]
    t = X @ axis
    perp = np.sqrt(np.maximum(np.einsum("ij,ij->i", X, X) - t * t, 0.0))
    best: tuple[float, np.ndarray, float] | None = None
    for trim in np.linspace(0.0, 1.0, 21):
        lo = t.min() + trim * perp.max()
        hi = t.max() - trim * perp.max()
        if hi <= lo:
            lo = hi = 0.5 * (t.min() + t.max())
        ends = np.stack([c + lo * axis, c + hi * axis])
        r = float(segment_distances(points, points, ends=ends).max())
        length = hi - lo
        volume = math.pi * r * r * length + 4.0 / 3.0 * math.pi * r**3
        if best is None or volume < best[0]:
            best = (volume, ends, r)
    assert best is not None
    return best[1], best[2]


def segment_distances(a: np.ndarray, b: np.ndarray, ends: np.ndarray | None = None) -> np.ndarray:
    """Distances [m] between segments ``a[i] = (a0, a1)`` and ``b[i]`` ((k, 2, 3) each), or,
    with ``ends`` (2, 3), between the points ``a`` (k, 3) and that one segment (``b`` unused).
    Closest points by the clamped closed form (Ericson, Real-Time Collision Detection, 5.1.9)."""
    if ends is not None:
        p0, d = ends[0], ends[1] - ends[0]
        dd = float(d @ d)
        s = np.clip((a - p0) @ d / dd, 0.0, 1.0) if dd > 0 else np.zeros(len(a))
        r = a - (p0 + s[:, None] * d)
        return np.sqrt(np.einsum("ij,ij->i", r, r))
    p1, p2 = a[:, 0], b[:, 0]
    d1, d2 = a[:, 1] - p1, b[:, 1] - p2
    r = p1 - p2
    aa = np.einsum("ij,ij->i", d1, d1) + 1e-18
    ee = np.einsum("ij,ij->i", d2, d2) + 1e-18
    bb = np.einsum("ij,ij->i", d1, d2)
    cc = np.einsum("ij,ij->i", d1, r)
    ff = np.einsum("ij,ij->i", d2, r)
    den = aa * ee - bb * bb
    s = np.clip((bb * ff - cc * ee) / np.maximum(den, 1e-18), 0.0, 1.0)
    t = (bb * s + ff) / ee
    s = np.where(
        t < 0.0,
        np.clip(-cc / aa, 0.0, 1.0),
        np.where(t > 1.0, np.clip((bb - cc) / aa, 0.0, 1.0), s),
    )
    t = np.clip(t, 0.0, 1.0)
    w = r + d1 * s[:, None] - d2 * t[:, None]
    return np.sqrt(np.einsum("ij,ij->i", w, w))


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Row-wise a × b of (k, 3) arrays into ``out`` (np.cross is slow on small arrays)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    np.subtract(a1 * b2, a2 * b1, out=out[:, 0])
    np.subtract(a2 * b0, a0 * b2, out=out[:, 1])
    np.subtract(a0 * b1, a1 * b0, out=out[:, 2])


def _vertices(geometry) -> np.ndarray | None:
    """(k, 3) vertices of a coal Convex (or BVH) geometry, or None for a primitive."""
    pts = getattr(geometry, "points", None)
    if pts is None:
        return None
    pts = pts() if callable(pts) else pts
    arr = np.asarray(pts, dtype=float)
    return arr if arr.ndim == 2 and arr.shape[1] == 3 and len(arr) else None


def _placement_view(model, data, gm, gd) -> np.ndarray | None:
    """A read-only (n_geom, 12) view of the geometry placements ``gd.oMg`` (rotation
    column-major, then translation), or None if Pinocchio does not store them as one evenly
    strided block of 12 doubles (checked here, values included, after one placement pass)."""
    oMg = gd.oMg
    ng = len(gm.geometryObjects)
    if ng == 0:
        return None
    rot = [oMg[k].rotation for k in range(ng)]
    addr = np.array([r.__array_interface__["data"][0] for r in rot], dtype=np.int64)
    first = rot[0]
    if first.strides != (8, 24) or first.dtype != np.float64:
        return None
    t_addr = oMg[0].translation.__array_interface__["data"][0]
    if t_addr != addr[0] + 72:
        return None
    stride = int(addr[1] - addr[0]) if ng > 1 else 96
    if stride < 96 or stride % 8 or np.any(addr != addr[0] + stride * np.arange(ng)):
        return None
    base = np.lib.stride_tricks.as_strided(
        first.T.reshape(-1)[:1], shape=(ng, 12), strides=(stride, 8), writeable=False
    )
    q = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
    pin.updateGeometryPlacements(model, data, gm, gd, np.where(np.isfinite(q), q, 0.0))
    ref = np.array(
        [np.concatenate([oMg[k].rotation.T.ravel(), oMg[k].translation]) for k in range(ng)]
    )
    if not np.array_equal(base, ref):
        return None
    return base
