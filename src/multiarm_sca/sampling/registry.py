"""Samplers by name, as the CLI and dataset attributes refer to them."""

from __future__ import annotations

from typing import Any

from multiarm_sca.sampling.balanced import BalancedSampler
from multiarm_sca.sampling.boundary import BoundarySampler
from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.sampling.near_surface import NearSurfaceSampler
from multiarm_sca.sampling.sampler import Sampler
from multiarm_sca.sampling.uniform import UniformSampler

SAMPLERS: dict[str, type[Sampler]] = {
    cls.name: cls for cls in (UniformSampler, BalancedSampler, BoundarySampler, NearSurfaceSampler)
}


def make_sampler(name: str, **settings: Any) -> Sampler:
    """A sampler by name (``uniform``, ``balanced``, ``boundary``, ``near-surface``) with its
    settings."""
    if name not in SAMPLERS:
        raise SamplingError(f"unknown sampler '{name}' (samplers: {', '.join(SAMPLERS)})")
    try:
        return SAMPLERS[name](**settings)
    except TypeError as exc:
        raise SamplingError(f"bad settings for sampler '{name}': {exc}") from None
