"""The uniform sampler: i.i.d. configurations from the joint-limit box."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiarm_sca.sampling.labeller import labels_of
from multiarm_sca.sampling.sampler import ChunkSample, Sampler, float32_limits, uniform_draw
from multiarm_sca.scene import Scene


@dataclass
class UniformSampler(Sampler):
    """q ~ U([lower, upper]) independently per row; labels are whatever the labeller says."""

    name = "uniform"

    def sample_chunk(
        self, scene: Scene, labeller, rng: np.random.Generator, rows: int
    ) -> ChunkSample:
        Q = uniform_draw(scene, rng, rows, float32_limits(scene))
        hit = labeller.collided(Q, check=False)
        return ChunkSample(Q.astype(np.float32), labels_of(hit), rows, int(hit.sum()))
