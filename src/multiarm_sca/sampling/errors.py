"""Errors of the sampling layer (labellers, samplers, dataset store)."""

from __future__ import annotations

from pathlib import Path

from multiarm_sca.scene.errors import MultiarmScaError


class SamplingError(MultiarmScaError):
    """Bad sampler or labeller settings (unknown sampler, non-positive n, bad ratio...)."""


class DatasetError(MultiarmScaError):
    """A dataset directory cannot be opened, created or resumed.

    Attributes:
        path: the dataset directory.
        reason: what is wrong with it.
    """

    def __init__(self, path: str | Path, reason: str):
        super().__init__(f"dataset {path}: {reason}")
        self.path = Path(path)
        self.reason = reason

    def __reduce__(self):  # picklable, so that it crosses process boundaries (joblib, Dask)
        return (type(self), (self.path, self.reason))
