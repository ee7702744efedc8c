"""The boundary sampler: pairs of configurations on both sides of the collision boundary."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.sampling.labeller import COLLIDED, FREE
from multiarm_sca.sampling.sampler import (
    ChunkSample,
    Sampler,
    draw_both_classes,
    float32_limits,
    round_float32,
)
from multiarm_sca.scene import Scene


def bisect_boundary(
    labeller, free: np.ndarray, collided: np.ndarray, tol: float, limits
) -> tuple[np.ndarray, np.ndarray, int]:
    """Bisect the segments ``[free_k, collided_k]`` until ``‖collided_k − free_k‖₂ ≤ tol``.

    All segments advance together: each round labels the midpoints of the unfinished ones in
    one batch. The invariant (one end free, the other collided) holds throughout, so each
    segment ends straddling a boundary crossing. A segment also stops when its float32
    midpoint equals an end (no finer float32 point exists).

    Returns:
        (free ends, collided ends, number of midpoints labelled).
    """
    lo, hi = free.copy(), collided.copy()
    active = np.flatnonzero(np.linalg.norm(hi - lo, axis=1) > tol)
    n_labelled = 0
    while active.size:
        mid = round_float32(0.5 * (lo[active] + hi[active]), limits)
        stuck = np.all((mid == lo[active]) | (mid == hi[active]), axis=1)
        active, mid = active[~stuck], mid[~stuck]
        if not active.size:
            break
        hit = labeller.collided(mid, check=False)
        n_labelled += len(mid)
        hi[active[hit]] = mid[hit]
        lo[active[~hit]] = mid[~hit]
        active = active[np.linalg.norm(hi[active] - lo[active], axis=1) > tol]
    return lo, hi, n_labelled


@dataclass
class BoundarySampler(Sampler):
    """Configurations within ``tol`` of the collision boundary, both sides kept.

    A chunk of ``rows`` uses ``ceil(rows / 2)`` segments between a uniform free and a uniform
    collided configuration (found by rejection sampling) and bisects them all together
    (:func:`bisect_boundary`). Rows come in pairs ``(free end, collided end)`` of one segment,
    the two ends at most ``tol`` apart in joint space.

    Args:
        tol: joint-space tolerance, Euclidean norm over all active joints [rad]
            (default 1e-3).
    """

    tol: float = 1e-3
    name = "boundary"

    def __post_init__(self):
        if not float(self.tol) > 0.0:
            raise SamplingError(f"tol must be > 0, got {self.tol}")
        self.tol = float(self.tol)

    def sample_chunk(
        self, scene: Scene, labeller, rng: np.random.Generator, rows: int
    ) -> ChunkSample:
        n_pairs = -(-rows // 2)
        free, col, seen, seen_c = draw_both_classes(scene, labeller, rng, n_pairs, n_pairs)
        lo, hi, _ = bisect_boundary(labeller, free, col, self.tol, float32_limits(scene))
        Q = np.stack([lo, hi], axis=1).reshape(-1, scene.n_active)[:rows]
        label = np.tile(np.array([FREE, COLLIDED], dtype=np.int8), n_pairs)[:rows]
        return ChunkSample(Q.astype(np.float32), label, seen, seen_c)
