"""Exceptions of the runtime layer (subclasses of :class:`MultiarmScaError` carrying context)."""

from __future__ import annotations

from pathlib import Path

from multiarm_sca.scene.errors import MultiarmScaError


class ModelFormatError(MultiarmScaError, ValueError):
    """A Γ model file (or the arrays of a model) is unreadable, malformed or does not match the
    scene it is loaded for.

    Attributes:
        path: the model file (``None`` for a model built from arrays).
        problem: what is wrong, without the file name.
    """

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        where = "model arrays" if self.path is None else f"model file {self.path.name}"
        super().__init__(f"{where}: {problem}")


class ControllerError(MultiarmScaError, ValueError):
    """The controller was given an invalid setting or input (other than a joint vector, which
    raises :class:`~multiarm_sca.scene.errors.JointVectorError`).

    Attributes:
        problem: what is wrong.
        value: the offending value, when there is one.
    """

    def __init__(self, problem: str, value: object = None):
        super().__init__(problem)
        self.problem = problem
        self.value = value
