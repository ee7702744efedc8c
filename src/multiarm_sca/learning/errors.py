"""Exceptions of the learning layer."""

from __future__ import annotations

from multiarm_sca.scene.errors import MultiarmScaError


class LearningError(MultiarmScaError):
    """Base class of the errors raised by :mod:`multiarm_sca.learning`."""


class TrainingDataError(LearningError, ValueError):
    """The training or evaluation data cannot be used (one class only, wrong shape, no features).

    Attributes:
        source: the dataset path or a short description of the data.
    """

    def __init__(self, message: str, source: str = ""):
        super().__init__(f"{source}: {message}" if source else message)
        self.source = source


class CalibrationError(LearningError, ValueError):
    """No calibration offset can reach the requested missed-collision rate."""
