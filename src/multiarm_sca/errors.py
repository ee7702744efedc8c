"""The exception base class of the project (defined in ``scene``, the bottom layer)."""

from multiarm_sca.scene.errors import MultiarmScaError, SceneError

__all__ = ["MultiarmScaError", "SceneError"]
