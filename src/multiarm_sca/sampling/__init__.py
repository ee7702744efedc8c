"""Sampling: exact collision labellers, samplers and the chunked, resumable dataset store.

:class:`FclLabeller` (python-fcl, the independent check) is imported on first use, so that
reading datasets needs only zarr (the ``train`` extra), not python-fcl (the ``data`` extra).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from multiarm_sca.sampling.balanced import BalancedSampler
from multiarm_sca.sampling.boundary import BoundarySampler, bisect_boundary
from multiarm_sca.sampling.clearance import DEFAULT_CAP, ClearanceLabeller, plain_clearance
from multiarm_sca.sampling.errors import DatasetError, SamplingError
from multiarm_sca.sampling.generate import generate_dataset, make_chunk
from multiarm_sca.sampling.labeller import COLLIDED, FREE, CollisionLabeller
from multiarm_sca.sampling.near_surface import NearSurfaceSampler
from multiarm_sca.sampling.registry import SAMPLERS, make_sampler
from multiarm_sca.sampling.sampler import ChunkSample, Sampler, chunk_rng
from multiarm_sca.sampling.store import Dataset, open_dataset
from multiarm_sca.sampling.uniform import UniformSampler

__all__ = [
    "COLLIDED",
    "DEFAULT_CAP",
    "FREE",
    "SAMPLERS",
    "BalancedSampler",
    "BoundarySampler",
    "ChunkSample",
    "ClearanceLabeller",
    "CollisionLabeller",
    "Dataset",
    "DatasetError",
    "FclLabeller",
    "NearSurfaceSampler",
    "Sampler",
    "SamplingError",
    "UniformSampler",
    "bisect_boundary",
    "chunk_rng",
    "generate_dataset",
    "make_chunk",
    "make_sampler",
    "open_dataset",
    "plain_clearance",
]

if TYPE_CHECKING:
    from multiarm_sca.sampling.fcl_labeller import FclLabeller


def __getattr__(name: str) -> Any:
    if name == "FclLabeller":
        from multiarm_sca.sampling.fcl_labeller import FclLabeller

        return FclLabeller
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
