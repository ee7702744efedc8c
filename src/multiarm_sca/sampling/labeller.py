"""The default collision labeller: Pinocchio + coal, broad phase, batched and multi-threaded."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.scene import Scene

#: configurations handed to one ``computeCollisionsInParallel`` call
BATCH = 16384

FREE = 1
COLLIDED = -1


def labels_of(collided: np.ndarray) -> np.ndarray:
    """Labels (N,) int8 from a boolean collided mask: −1 where True, +1 elsewhere."""
    return np.where(collided, np.int8(COLLIDED), np.int8(FREE))


def pair_geometry_model(scene: Scene, arm_pair: Sequence[int | str] | None) -> pin.GeometryModel:
    """The scene's geometry model, restricted to the collision pairs of one arm pair.

    Args:
        scene: the scene.
        arm_pair: ``(a, b)`` arm indices or names, or None for every pair of the scene.

    Returns:
        ``scene.geom_model`` itself when ``arm_pair`` is None, else a copy whose collision
        pairs are ``scene.collision_pairs[scene.pair_collision_indices[(a, b)]]``.
    """
    if arm_pair is None:
        return scene.geom_model
    key = scene.arm_pair(arm_pair)
    gm = scene.geom_model.copy()
    gm.removeAllCollisionPairs()
    for k in scene.pair_collision_indices[key]:
        i, j = scene.collision_pairs[int(k)]
        gm.addCollisionPair(pin.CollisionPair(i, j))
    return gm


class CollisionLabeller:
    """Exact collision labels of joint configurations (coal meshes, broad phase).

    A configuration is collided (label −1) when any checked geometry pair is in contact or
    penetrating, free (+1) otherwise; with the scene option ``geometry.inflation`` = m > 0, a
    pair also counts as collided when its distance is below m (coal security margin). The
    checked pairs are the scene's collision pairs (``scene.collision_pairs``), or those of one
    arm pair. Labelling runs ``pin.computeCollisionsInParallel`` over batches of
    configurations with a pool of dynamic-AABB-tree broad-phase managers (one per thread); the
    broad phase only reports registered collision pairs, so the result equals a loop over
    ``pin.computeCollisions``.

    Not thread-safe: use one labeller per thread or process.

    Args:
        scene: the scene.
        n_threads: threads used per batch (default ``os.cpu_count()``).
        arm_pair: ``(a, b)`` arm indices or names to restrict the check to that pair's
            geometry pairs (``scene.pair_collision_indices[(a, b)]``); None checks all pairs.
    """

    def __init__(
        self,
        scene: Scene,
        n_threads: int | None = None,
        arm_pair: Sequence[int | str] | None = None,
    ):
        self.scene = scene
        self.n_threads = int(os.cpu_count() or 1) if n_threads is None else int(n_threads)
        if self.n_threads < 1:
            raise SamplingError(f"n_threads must be >= 1, got {n_threads}")
        self.arm_pair = None if arm_pair is None else scene.arm_pair(arm_pair)
        self.geom_model = pair_geometry_model(scene, arm_pair)
        self._pool = pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(
            scene.model, self.geom_model, self.n_threads
        )
        self.inflation = float(scene.geometry.inflation)
        if self.inflation > 0.0:
            n_geom = len(self.geom_model.geometryObjects)
            margins = np.full((n_geom, n_geom), self.inflation)
            for gd in self._pool.getGeometryDatas():  # references to the pool's data
                gd.setSecurityMargins(self.geom_model, margins)
        self._data = scene.model.createData()
        self._geom_data = self.geom_model.createData()

    def collided(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Boolean (N,) array, True where the configuration is collided.

        Args:
            Q: (N, n_active) joint vectors in scene order [rad or m].
            check: validate shape, finiteness and limits first (``scene.check_batch``).
        """
        Q = self.scene.check_batch(Q) if check else np.asarray(Q, dtype=float)
        out = np.empty(Q.shape[0], dtype=bool)
        Qp = self.scene.to_pinocchio(Q)
        for start in range(0, Q.shape[0], BATCH):
            block = np.asfortranarray(Qp[start : start + BATCH].T, dtype=float)
            out[start : start + BATCH] = pin.computeCollisionsInParallel(
                self.n_threads, self._pool, block, True
            )
        return out

    def label(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Labels (N,) int8: +1 free, −1 collided, for Q (N, n_active) in scene order."""
        return labels_of(self.collided(Q, check=check))

    def distance(self, Q: np.ndarray, check: bool = True) -> np.ndarray:
        """Minimum distance [m] (N,) float64 between the checked geometry pairs (coal), minus
        the scene's inflation.

        The value is the exact separation for free configurations (so > 0 exactly when the
        label is free, up to coal's tolerances); for collided ones it is ≤ 0 (coal's signed
        estimate, not a reliable penetration depth). Runs one
        ``pin.computeDistances`` per configuration (all checked pairs, no broad phase), so it is
        much slower than :meth:`label`; meant for boundary analysis on small sets.
        """
        Q = self.scene.check_batch(Q) if check else np.asarray(Q, dtype=float)
        Qp = self.scene.to_pinocchio(Q)
        model, data, gm, gd = self.scene.model, self._data, self.geom_model, self._geom_data
        out = np.empty(Q.shape[0])
        for n in range(Q.shape[0]):
            pin.computeDistances(model, data, gm, gd, Qp[n])
            out[n] = min(r.min_distance for r in gd.distanceResults)
        return out - self.inflation
