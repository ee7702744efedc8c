"""Exact signed clearance labels: the minimum mesh distance over the checked geometry pairs.

Meaning of the value c(q) [m] (float64 here, stored as float32):

- free configurations (no checked pair in contact): the exact minimum distance between the
  collision meshes (coal's BVH distance) over the checked pairs, minus the scene's
  ``geometry.inflation``, clipped above at the cap D: ``0 < c ≤ D``;
- in contact: ``c = −p`` with p the largest penetration depth, over the contacting pairs, of
  the two geometries' convex hulls (coal's GJK/EPA on ``buildConvexHull``), so ``c ≤ 0``
  exactly when the configuration is collided. (The hulls are within a fraction of a
  millimetre of the Panda meshes near contact; the depth of the meshes themselves is not
  defined by coal.)

Only pairs whose bounding-sphere lower bound is below D are looked at, and of those only the
ones that can still lower the minimum (branch and bound): pairs in increasing order of their
sphere bound, a convex-hull distance (GJK, a lower bound of the mesh distance since the hull
contains the mesh) first, and the mesh distance only if the hull distance is below the best
value so far. The result equals a plain loop over ``pin.computeDistances`` (tested) at a
fraction of its cost.
"""

from __future__ import annotations

from collections.abc import Sequence

import coal
import numpy as np
import pinocchio as pin

from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.scene import Scene
from multiarm_sca.scene.bodies import geometry_vertices, joint_placements

#: default clearance cap D [m]
DEFAULT_CAP = 0.2


def check_cap(cap: float) -> float:
    """``cap`` as a float if it is a finite positive distance [m], else SamplingError."""
    cap = float(cap)
    if not (np.isfinite(cap) and cap > 0.0):
        raise SamplingError(f"the clearance cap must be a positive distance in metres, got {cap}")
    return cap


class ClearanceLabeller:
    """Exact signed inter-arm clearance of configurations (see the module docstring).

    Not thread-safe: one labeller per thread or process (the dataset workers each own one).

    Args:
        scene: the scene.
        cap: clip value D [m] (> 0).
        arm_pair: ``(a, b)`` arm indices or names to look only at that pair's geometry pairs.
    """

    def __init__(
        self, scene: Scene, cap: float = DEFAULT_CAP, arm_pair: Sequence[int | str] | None = None
    ):
        self.scene = scene
        self.cap = check_cap(cap)
        self.arm_pair = None if arm_pair is None else scene.arm_pair(arm_pair)
        pairs = np.asarray(scene.collision_pairs, dtype=np.intp)
        if self.arm_pair is not None:
            pairs = pairs[scene.pair_collision_indices[self.arm_pair]]
        self.pairs = pairs
        gm = scene.geom_model
        self._meshes = [o.geometry for o in gm.geometryObjects]
        self._hulls = []
        centres, radii = [], []
        for o in gm.geometryObjects:
            geo = o.geometry
            V = geometry_vertices(geo)
            c = 0.5 * (V.min(axis=0) + V.max(axis=0))
            radii.append(float(np.linalg.norm(V - c, axis=1).max()))
            centres.append(o.placement.rotation @ c + o.placement.translation)
            if hasattr(geo, "buildConvexHull") and type(geo).__name__.startswith("BVHModel"):
                mesh = geo.clone()
                mesh.buildConvexHull(True, "Qt")
                self._hulls.append(mesh.convex)
            else:
                self._hulls.append(geo)  # primitives and convex geometry are their own hull
        self._is_hull = [h is m for h, m in zip(self._hulls, self._meshes, strict=True)]
        self._centres = np.asarray(centres)  # in the parent joint frame
        self._gjoint = np.array([o.parentJoint for o in gm.geometryObjects], dtype=np.intp)
        self._reach = np.asarray(radii)[pairs[:, 0]] + np.asarray(radii)[pairs[:, 1]]
        self.inflation = float(scene.geometry.inflation)
        self._data = scene.model.createData()
        self._geom_data = gm.createData()
        self._views = joint_placements(scene.model, self._data)
        self._request = coal.DistanceRequest()

    # ------------------------------------------------------------------ pieces
    def _place(self, q_pin: np.ndarray) -> np.ndarray:
        """Geometry placements for q; returns the sphere bounds (n_pairs,) [m]."""
        sc = self.scene
        pin.updateGeometryPlacements(sc.model, self._data, sc.geom_model, self._geom_data, q_pin)
        if self._views is not None:
            R, t = self._views
            Rg, tg = R[self._gjoint], t[self._gjoint]
        else:
            oMi = self._data.oMi
            Rg = np.array([oMi[j].rotation for j in self._gjoint])
            tg = np.array([oMi[j].translation for j in self._gjoint])
        world = np.einsum("gij,gj->gi", Rg, self._centres) + tg
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        return np.linalg.norm(world[i] - world[j], axis=1) - self._reach

    def _distance(self, a, b, i: int, j: int) -> float:
        # a fresh result each time: a reused one carries GJK state from the previous query,
        # which changes the last digits with the order of the queries
        res = coal.DistanceResult()
        oMg = self._geom_data.oMg
        coal.distance(a, oMg[i], b, oMg[j], self._request, res)
        return float(res.min_distance)

    def _pair_value(self, i: int, j: int, hull_d: float) -> float:
        """Signed value of pair (i, j) given its hull distance: the mesh distance when the
        meshes are apart, minus the hull penetration depth when they touch."""
        if self._is_hull[i] and self._is_hull[j]:
            return hull_d
        mesh_d = self._distance(self._meshes[i], self._meshes[j], i, j)
        if mesh_d > 0.0:
            return mesh_d
        return min(hull_d, 0.0)

    def _one(self, q_pin: np.ndarray) -> float:
        bound = self._place(q_pin)
        limit = self.cap + self.inflation
        best = limit
        for k in np.argsort(bound).tolist():
            if bound[k] >= best:
                break
            i, j = int(self.pairs[k, 0]), int(self.pairs[k, 1])
            h = self._distance(self._hulls[i], self._hulls[j], i, j)
            if h >= best:
                continue
            best = min(best, self._pair_value(i, j, h))
        return min(best - self.inflation, self.cap)

    # ------------------------------------------------------------------ API
    def clearance(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Signed clearance (N,) float64 [m] of Q (N, n_active) in scene order, clipped at the
        cap (see the module docstring for the meaning of negative values)."""
        Q = self.scene.check_batch(Q) if check else np.asarray(Q, dtype=float)
        Qp = self.scene.to_pinocchio(Q)
        return np.array([self._one(q) for q in Qp], dtype=float)

    def geometry_pair_distances(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Signed distances (N, n_pairs) [m] of every checked pair (``self.pairs``), by the
        same rule as :meth:`clearance` per pair (mesh distance when apart, minus the hull
        depth in contact; the cap where the sphere bound is at or above it). For training
        per-pair models."""
        out = np.full((len(Q), len(self.pairs)), self.cap)
        limit = self.cap + self.inflation
        for n, k, i, j, h in self._hull_distances(Q, check):
            if h < limit:
                out[n, k] = min(self._pair_value(i, j, h) - self.inflation, self.cap)
        return out

    def hull_pair_distances(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Convex-hull distances (N, n_pairs) [m] of every checked pair (GJK/EPA, signed,
        minus the inflation, capped; the cap where the sphere bound is at or above it): a
        lower bound of the mesh distances, within a fraction of a millimetre of them near
        contact on the Panda meshes, and several times cheaper (training targets)."""
        out = np.full((len(Q), len(self.pairs)), self.cap)
        for n, k, _, _, h in self._hull_distances(Q, check):
            out[n, k] = min(h - self.inflation, self.cap)
        return out

    def _hull_distances(self, Q: np.ndarray, check: bool):
        """``(row, pair, i, j, hull distance)`` of every pair of every row of Q whose sphere
        bound is below the cap (plus the inflation)."""
        Q = self.scene.check_batch(Q) if check else np.asarray(Q, dtype=float)
        limit = self.cap + self.inflation
        for n, q in enumerate(self.scene.to_pinocchio(Q)):
            bound = self._place(q)
            for k in np.flatnonzero(bound < limit).tolist():
                i, j = int(self.pairs[k, 0]), int(self.pairs[k, 1])
                yield n, k, i, j, self._distance(self._hulls[i], self._hulls[j], i, j)


def plain_clearance(scene: Scene, Q: np.ndarray, cap: float = DEFAULT_CAP) -> np.ndarray:
    """Reference: one ``pin.computeDistances`` over every checked pair per configuration, the
    minimum, minus the inflation, clipped at ``cap`` (no broad phase; for free configurations
    the same value as :class:`ClearanceLabeller`; in contact coal's mesh value, ≤ 0)."""
    Q = scene.check_batch(Q)
    Qp = scene.to_pinocchio(Q)
    data, gd = scene.model.createData(), scene.geom_model.createData()
    out = np.empty(len(Qp))
    for n, q in enumerate(Qp):
        pin.computeDistances(scene.model, data, scene.geom_model, gd, q)
        out[n] = min(r.min_distance for r in gd.distanceResults)
    return np.minimum(out - float(scene.geometry.inflation), float(cap))
