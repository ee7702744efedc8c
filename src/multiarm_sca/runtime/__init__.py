"""Run time: the Γ evaluator (reads exported model files) and the self-collision QP controller.

Imports numpy, pinocchio and proxsuite only (and :mod:`multiarm_sca.scene`): this is what a
robot computer loads.
"""

from __future__ import annotations

from multiarm_sca.runtime.errors import ControllerError, ModelFormatError
from multiarm_sca.runtime.model_file import ModelFile, read_model_file, save_model

__all__ = [
    "ControllerError",
    "ModelFile",
    "ModelFormatError",
    "read_model_file",
    "save_model",
]
