"""multiarm-sca: learned self-collision avoidance for multi-arm robots."""

from multiarm_sca.scene.errors import MultiarmScaError

__version__ = "0.2.0"

__all__ = ["MultiarmScaError", "__version__"]
