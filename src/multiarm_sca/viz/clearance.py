"""Exact clearance of every checked geometry pair of a scene at one configuration, and the
colours the viewer shows it with."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from multiarm_sca.scene import Scene

#: clearance [m] at and above which a pair is drawn fully green
FAR = 0.3


@dataclass
class PairClearances:
    """Distances of the checked geometry pairs at one q.

    Attributes:
        distance: (n_pairs,) coal minimum distance [m] minus the scene's inflation, in the order
            of ``scene.collision_pairs``; ≤ 0 for a pair in contact (coal's signed estimate).
        points: (n_pairs, 2, 3) the nearest points of each pair [m, world].
        per_geometry: (n_geometries,) the smallest distance of the pairs each geometry is in
            (inf for a geometry in no checked pair).
        per_arm_pair: ``{(a, b): min distance}`` over the pairs of each arm pair [m].
    """

    distance: np.ndarray
    points: np.ndarray
    per_geometry: np.ndarray
    per_arm_pair: dict[tuple[int, int], float]

    def closest(self, k: int) -> np.ndarray:
        """Indices of the ``k`` pairs with the smallest distance, closest first."""
        k = min(int(k), len(self.distance))
        return np.argsort(self.distance, kind="stable")[:k]


class ClearanceMeter:
    """Runs ``pin.computeDistances`` over the scene's checked pairs (all of them: no broad
    phase, tens of ms on panda-pair), with its own Pinocchio data (not thread-safe)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self._gm = scene.geom_model
        self._data = scene.model.createData()
        self._gd = self._gm.createData()
        pairs = np.asarray(scene.collision_pairs, dtype=np.intp)
        self._first, self._second = pairs[:, 0], pairs[:, 1]
        self._inflation = float(scene.geometry.inflation)

    def __call__(self, q: np.ndarray) -> PairClearances:
        """Clearances at q (scene order, checked against the limits)."""
        sc = self.scene
        q = sc.check_q(q)
        pin.computeDistances(sc.model, self._data, self._gm, self._gd, sc.to_pinocchio(q))
        results = self._gd.distanceResults
        d = np.array([r.min_distance for r in results]) - self._inflation
        P = np.array([[r.getNearestPoint1(), r.getNearestPoint2()] for r in results])
        per_geom = np.full(len(self._gm.geometryObjects), np.inf)
        np.minimum.at(per_geom, self._first, d)
        np.minimum.at(per_geom, self._second, d)
        per_arm = {key: float(d[idx].min()) for key, idx in sc.pair_collision_indices.items()}
        return PairClearances(d, P, per_geom, per_arm)

    def placements(self) -> list[pin.SE3]:
        """World placements of the collision geometries after the last call."""
        return list(self._gd.oMg)


def clearance_colors(d: np.ndarray, far: float = FAR) -> np.ndarray:
    """RGB uint8 (..., 3) for distances d [m]: red at contact (d ≤ 0), through orange and
    yellow to green at ``far`` and beyond; grey for inf (not checked)."""
    d = np.asarray(d, dtype=float)
    s = np.clip(d / far, 0.0, 1.0)
    red = np.array([220, 40, 40], float)
    yellow = np.array([240, 200, 40], float)
    green = np.array([60, 180, 90], float)
    lo = s < 0.5
    t = np.where(lo, s * 2.0, (s - 0.5) * 2.0)[..., None]
    rgb = np.where(lo[..., None], red + t * (yellow - red), yellow + t * (green - yellow))
    rgb = np.where((d <= 0.0)[..., None], red, rgb)
    rgb = np.where(np.isinf(d)[..., None], np.array([170, 170, 170], float), rgb)
    return rgb.round().astype(np.uint8)
