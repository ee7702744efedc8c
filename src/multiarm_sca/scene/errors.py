"""Exceptions. :class:`MultiarmScaError` is the base class of every error the project raises
on purpose; subclasses carry the context of the failure."""

from __future__ import annotations


class MultiarmScaError(Exception):
    """Base class of all multiarm-sca errors (the CLI prints these as one line)."""


class SceneError(MultiarmScaError):
    """A scene cannot be built: unknown name, bad TOML, missing URDF or mesh, bad joint names."""


class JointVectorError(MultiarmScaError, ValueError):
    """A joint vector has the wrong shape, is not finite or lies outside the joint limits.

    Attributes:
        q: the offending vector (or batch).
        reason: short description of what is wrong.
    """

    def __init__(self, reason: str, q=None):
        super().__init__(reason)
        self.reason = reason
        self.q = q
