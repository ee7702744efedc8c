"""The balanced sampler: collided and free configurations in a requested ratio."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.sampling.labeller import COLLIDED, FREE
from multiarm_sca.sampling.sampler import ChunkSample, Sampler, draw_both_classes
from multiarm_sca.scene import Scene


@dataclass
class BalancedSampler(Sampler):
    """Rejection sampling from the uniform distribution until each class has its quota.

    Each chunk of ``rows`` holds ``round(ratio · rows)`` collided and the rest free
    configurations, shuffled; within a class the rows are uniform over that class's region.
    The uniform draws seen give the base collision rate.

    Args:
        ratio: fraction of collided rows, in [0, 1] (default 0.5).
    """

    ratio: float = 0.5
    name = "balanced"

    def __post_init__(self):
        if not 0.0 <= float(self.ratio) <= 1.0:
            raise SamplingError(f"ratio must be in [0, 1], got {self.ratio}")
        self.ratio = float(self.ratio)

    def sample_chunk(
        self, scene: Scene, labeller, rng: np.random.Generator, rows: int
    ) -> ChunkSample:
        n_col = round(self.ratio * rows)
        free, col, seen, seen_c = draw_both_classes(scene, labeller, rng, rows - n_col, n_col)
        Q = np.concatenate([col, free])
        label = np.concatenate([np.full(len(col), COLLIDED), np.full(len(free), FREE)])
        order = rng.permutation(rows)
        return ChunkSample(Q[order].astype(np.float32), label[order].astype(np.int8), seen, seen_c)
