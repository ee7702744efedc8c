"""The 3-D browser viewer (``multiarm-sca view``, extra ``[viewer]``): a scene with its visual and
collision geometry, bases, frames and key points; the checked geometry pairs coloured by their
exact clearance; joint sliders with Γ and the exact label; episode replays from
``simulate --export``; modulated DS streamlines around obstacles.

Built on viser (a web server with a three.js client). Everything but the GUI wiring is plain
numpy and Pinocchio, so it is tested without a browser; ``tests/test_viz_browser.py`` opens the
viewer in headless Chromium.
"""

from __future__ import annotations

from multiarm_sca.viz.errors import ViewerError, require_viser

__all__ = ["ViewerError", "require_viser"]
