"""Errors of the DS-modulation package; all derive from :class:`ModulationError`."""

from __future__ import annotations

from multiarm_sca.scene.errors import MultiarmScaError


class ModulationError(MultiarmScaError):
    """Base class of the errors raised by :mod:`multiarm_sca.runtime.modulation`."""


class ObstacleSpecError(ModulationError, ValueError):
    """An obstacle or modulation parameter is invalid.

    Attributes:
        parameter: name of the offending parameter.
        value: the value that was given.
    """

    def __init__(self, parameter: str, value: object, reason: str):
        super().__init__(f"{parameter}={value!r}: {reason}")
        self.parameter = parameter
        self.value = value


class DimensionError(ModulationError, ValueError):
    """An array does not have the state dimension expected.

    Attributes:
        expected: expected dimension (or shape description).
        got: the shape that was given.
    """

    def __init__(self, what: str, expected: object, got: object):
        super().__init__(f"{what}: expected dimension {expected}, got shape {got}")
        self.expected = expected
        self.got = got
