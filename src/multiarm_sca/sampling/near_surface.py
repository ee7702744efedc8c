"""The near-surface sampler: configurations scattered around the collision boundary, for
clearance labels concentrated in the band a clearance model must get right."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiarm_sca.sampling.boundary import bisect_boundary
from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.sampling.labeller import labels_of
from multiarm_sca.sampling.sampler import (
    ChunkSample,
    Sampler,
    draw_both_classes,
    float32_limits,
    round_float32,
)
from multiarm_sca.scene import Scene


@dataclass
class NearSurfaceSampler(Sampler):
    """Boundary points perturbed in joint space, both sides kept.

    A chunk of ``rows`` bisects ``ceil(rows / per_point)`` segments between a uniform free and
    a uniform collided configuration down to ``tol`` (as the boundary sampler), then draws
    ``per_point`` configurations around the free end of each: ``q = q_b + sigma · ρ · z``, z
    standard normal in R^n, ρ uniform in [0, 1] (so the distances to the boundary spread from
    zero to a few ``sigma``), clipped to the limits and labelled. Rows of one boundary point
    are consecutive.

    Args:
        sigma: perturbation scale per joint [rad] (default 0.05).
        per_point: configurations drawn around each boundary point (default 4).
        tol: bisection tolerance [rad] (default 1e-3).
    """

    sigma: float = 0.05
    per_point: int = 4
    tol: float = 1e-3
    name = "near-surface"

    def __post_init__(self):
        if not float(self.sigma) > 0.0:
            raise SamplingError(f"sigma must be > 0, got {self.sigma}")
        if int(self.per_point) < 1 or int(self.per_point) != self.per_point:
            raise SamplingError(f"per_point must be a positive integer, got {self.per_point}")
        if not float(self.tol) > 0.0:
            raise SamplingError(f"tol must be > 0, got {self.tol}")
        self.sigma, self.per_point, self.tol = (
            float(self.sigma),
            int(self.per_point),
            float(self.tol),
        )

    def sample_chunk(
        self, scene: Scene, labeller, rng: np.random.Generator, rows: int
    ) -> ChunkSample:
        n_points = -(-rows // self.per_point)
        free, col, seen, seen_c = draw_both_classes(scene, labeller, rng, n_points, n_points)
        limits = float32_limits(scene)
        lo, _, _ = bisect_boundary(labeller, free, col, self.tol, limits)
        base = np.repeat(lo, self.per_point, axis=0)[:rows]
        z = rng.standard_normal(base.shape)
        rho = rng.uniform(0.0, 1.0, size=(len(base), 1))
        Q = round_float32(base + self.sigma * rho * z, limits)
        label = labels_of(labeller.collided(Q, check=False))
        return ChunkSample(Q.astype(np.float32), label, seen, seen_c)
