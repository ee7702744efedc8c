"""Ground truth for the closed loop: exact mesh collision check and exact minimum inter-arm
distance of one configuration.

* :meth:`GroundTruth.collided`: the scene's :class:`~multiarm_sca.sampling.CollisionLabeller`
  with a 1-row batch (coal meshes, dynamic-AABB broad phase).
* :meth:`GroundTruth.clearance`: the exact minimum distance [m] between the geometries of
  every arm pair. Instead of a distance query for every mesh pair, each geometry's bounding
  sphere (centre ``c``, radius ``r`` of its local AABB) gives the lower bound
  ``d_ij ≥ ‖c_i − c_j‖ − r_i − r_j``; the pairs are visited in increasing bound order and the
  search stops once the bound exceeds the best exact distance found, so the result equals the
  full minimum at a fraction of the cost. For collided configurations the value is ≤ 0 (coal's
  signed estimate, not a reliable depth).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.scene import Scene
from multiarm_sca.sim.errors import SimulationError


class GroundTruth:
    """Exact collision state and clearance of single configurations of a scene.

    Not thread-safe (owns Pinocchio data): one per process or thread.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self._labeller = CollisionLabeller(scene, n_threads=1)
        self._model = scene.model
        self._data = scene.model.createData()
        self._gm = scene.geom_model
        self._gd = scene.geom_model.createData()
        centres, radii = [], []
        for g in self._gm.geometryObjects:
            geo = g.geometry
            if hasattr(geo, "computeLocalAABB"):
                geo.computeLocalAABB()
            centres.append(np.asarray(geo.aabb_center, dtype=float))
            radii.append(float(geo.aabb_radius))
        self._centres = np.asarray(centres)
        self._radii = np.asarray(radii)
        pairs = np.asarray(scene.collision_pairs, dtype=np.intp)
        self._pi, self._pj = pairs[:, 0], pairs[:, 1]
        self._pair_slices = {
            key: np.asarray(idx, dtype=np.intp) for key, idx in scene.pair_collision_indices.items()
        }
        self.distance_calls = 0  # exact pair distances computed so far (pruning statistics)

    def collided(self, q: np.ndarray) -> bool:
        """True when any inter-arm geometry pair touches or penetrates at q (scene order)."""
        return bool(self._labeller.collided(np.asarray(q, dtype=float)[None], check=False)[0])

    def clearance(self, q: np.ndarray) -> dict[tuple[int, int], float]:
        """Exact minimum distance [m] between the geometries of each arm pair at q."""
        pin.updateGeometryPlacements(
            self._model, self._data, self._gm, self._gd, self.scene.to_pinocchio(q)
        )
        oMg = self._gd.oMg
        world = np.empty_like(self._centres)
        for k, c in enumerate(self._centres):
            M = oMg[k]
            world[k] = M.rotation @ c + M.translation
        bound = (
            np.linalg.norm(world[self._pi] - world[self._pj], axis=1)
            - self._radii[self._pi]
            - self._radii[self._pj]
        )
        out: dict[tuple[int, int], float] = {}
        for key, idx in self._pair_slices.items():
            order = idx[np.argsort(bound[idx])]
            best = np.inf
            for k in order:
                if bound[k] >= best:
                    break
                res = pin.computeDistance(self._gm, self._gd, int(k))
                self.distance_calls += 1
                best = min(best, float(res.min_distance))
            out[key] = best
        return out

    def min_clearance(self, q: np.ndarray) -> float:
        """Minimum over all arm pairs of :meth:`clearance` [m]."""
        return min(self.clearance(q).values())

    def free_configuration(
        self, rng: np.random.Generator, clearance: float = 0.0, tries: int = 1000
    ) -> np.ndarray:
        """The first uniform random configuration (from ``rng``) that is collision-free with at
        least ``clearance`` [m] between the arms.

        Raises:
            SimulationError: none among ``tries`` draws.
        """
        sc = self.scene
        for _ in range(tries):
            q = rng.uniform(sc.lower, sc.upper)
            if not self.collided(q) and self.min_clearance(q) >= clearance:
                return q
        raise SimulationError(
            f"no configuration with {clearance} m clearance in {tries} draws (scene '{sc.name}')"
        )
