"""Errors of the viewer, and the check for its optional dependency."""

from __future__ import annotations

from types import ModuleType

from multiarm_sca.scene.errors import MultiarmScaError

#: what to install for the viewer
EXTRA_HINT = "pip install 'multiarm-sca[viewer]'"


class ViewerError(MultiarmScaError):
    """The viewer cannot start or show what was asked (missing extra, bad file, bad option)."""


def require_viser() -> ModuleType:
    """The ``viser`` module, or a :class:`ViewerError` that names the extra to install."""
    try:
        import viser
    except ModuleNotFoundError as exc:
        if exc.name != "viser":
            raise
        raise ViewerError(
            f"the viewer needs viser, from the [viewer] extra: {EXTRA_HINT}"
        ) from None
    return viser
