"""An independent collision labeller on python-fcl, to cross-check the default one.

The same geometry (the meshes' vertices and triangles as loaded into the scene, or the same
primitives) is rebuilt as python-fcl objects and placed with Pinocchio's forward kinematics
(``oMg``). The broad phase is a vectorised bounding-sphere test over the scene's collision pairs;
candidate pairs go to ``fcl.collide``. Nothing of coal's collision code is used.
"""

from __future__ import annotations

from collections.abc import Sequence

import fcl
import numpy as np
import pinocchio as pin

from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.sampling.labeller import labels_of
from multiarm_sca.scene import Scene


def build_fcl_geometry(geometry) -> tuple[object, np.ndarray, float]:
    """python-fcl geometry for a coal geometry, with its bounding sphere in the local frame.

    Returns:
        (fcl geometry, centre (3,) [m], radius [m]).
    """
    kind = type(geometry).__name__
    if kind.startswith("BVHModel"):
        verts = np.asarray(geometry.vertices(), dtype=float).copy()
        tris = np.array(
            [[geometry.tri_indices(k)[c] for c in range(3)] for k in range(geometry.num_tris)],
            dtype=np.int64,
        )
        mesh = fcl.BVHModel()
        mesh.beginModel(len(verts), len(tris))
        mesh.addSubModel(verts, tris)
        mesh.endModel()
        centre = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
        return mesh, centre, float(np.linalg.norm(verts - centre, axis=1).max())
    zero = np.zeros(3)
    if kind == "Box":
        half = np.asarray(geometry.halfSide, dtype=float)
        return fcl.Box(*(2.0 * half)), zero, float(np.linalg.norm(half))
    if kind == "Sphere":
        return fcl.Sphere(float(geometry.radius)), zero, float(geometry.radius)
    if kind == "Cylinder":
        r, h = float(geometry.radius), float(geometry.halfLength)
        return fcl.Cylinder(r, 2.0 * h), zero, float(np.hypot(r, h))
    if kind == "Capsule":
        r, h = float(geometry.radius), float(geometry.halfLength)
        return fcl.Capsule(r, 2.0 * h), zero, r + h
    raise SamplingError(f"the python-fcl labeller does not support {kind} geometry")


class FclLabeller:
    """Collision labels from python-fcl (cross-check of :class:`CollisionLabeller`).

    Same convention: +1 free, −1 collided (any checked pair in contact or penetrating, or
    closer than the scene's ``geometry.inflation``, checked with ``fcl.distance``).
    Single-threaded, one configuration at a time: a few thousand labels per second.

    Args:
        scene: the scene.
        arm_pair: restrict to one arm pair's geometry pairs, as in :class:`CollisionLabeller`.
    """

    def __init__(self, scene: Scene, arm_pair: Sequence[int | str] | None = None):
        self.scene = scene
        pairs = np.asarray(scene.collision_pairs, dtype=np.intp)
        if arm_pair is not None:
            pairs = pairs[scene.pair_collision_indices[scene.arm_pair(arm_pair)]]
        self._pi, self._pj = pairs[:, 0], pairs[:, 1]
        self._objects = []
        centres, radii = [], []
        for g in scene.geom_model.geometryObjects:
            geom, c, r = build_fcl_geometry(g.geometry)
            self._objects.append(fcl.CollisionObject(geom, fcl.Transform()))
            centres.append(c)
            radii.append(r)
        self._centres = np.asarray(centres)
        self.inflation = float(scene.geometry.inflation)
        self._reach = np.asarray(radii)[self._pi] + np.asarray(radii)[self._pj] + self.inflation
        self._data = scene.model.createData()
        self._geom_data = scene.geom_model.createData()
        self._request = fcl.CollisionRequest()

    def _collided_one(self, q_pin: np.ndarray) -> bool:
        sc = self.scene
        pin.updateGeometryPlacements(sc.model, self._data, sc.geom_model, self._geom_data, q_pin)
        oMg = self._geom_data.oMg
        R = np.array([M.rotation for M in oMg])
        t = np.array([M.translation for M in oMg])
        world_centres = t + np.einsum("gij,gj->gi", R, self._centres)
        d = np.linalg.norm(world_centres[self._pi] - world_centres[self._pj], axis=1)
        cand = np.flatnonzero(d <= self._reach)
        if cand.size == 0:
            return False
        placed: set[int] = set()
        for k in cand:
            i, j = int(self._pi[k]), int(self._pj[k])
            for g in (i, j):
                if g not in placed:
                    self._objects[g].setTransform(fcl.Transform(R[g], t[g]))
                    placed.add(g)
            if self._pair_collided(self._objects[i], self._objects[j]):
                return True
        return False

    def _pair_collided(self, a, b) -> bool:
        if fcl.collide(a, b, self._request, fcl.CollisionResult()):
            return True
        return self.inflation > 0.0 and fcl.distance(a, b) < self.inflation

    def collided(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Boolean (N,) array, True where collided, for Q (N, n_active) in scene order."""
        Q = self.scene.check_batch(Q) if check else np.asarray(Q, dtype=float)
        Qp = self.scene.to_pinocchio(Q)
        return np.array([self._collided_one(q) for q in Qp], dtype=bool)

    def label(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Labels (N,) int8: +1 free, −1 collided."""
        return labels_of(self.collided(Q, check=check))
