"""Sampling: exact collision labellers, samplers and the chunked, resumable dataset store."""

from __future__ import annotations

from multiarm_sca.sampling.errors import DatasetError, SamplingError
from multiarm_sca.sampling.labeller import COLLIDED, FREE, CollisionLabeller

__all__ = ["COLLIDED", "FREE", "CollisionLabeller", "DatasetError", "SamplingError"]
