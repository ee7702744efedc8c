"""The viewer in a real browser: headless Chromium (Debian's package, `make browser`) opens it on
a free localhost port, and its screenshots show the robots and an episode replay.

Skipped when no Chromium or no playwright/viser is installed. WebGL runs in software
(SwiftShader), so each screenshot takes seconds to tens of seconds on a loaded machine.
"""

from __future__ import annotations

import io
import socket

import numpy as np
import pytest

from multiarm_sca.cli import main
from multiarm_sca.scene import load_scene

pytest.importorskip(
    "viser", reason="the viewer needs the [viewer] extra (pip install -e '.[viewer]')"
)
pytest.importorskip("playwright", reason="the browser test needs playwright (the [viewer] extra)")

from multiarm_sca.viz.browser import find_chromium, screenshot

if find_chromium() is None:
    pytest.skip(
        "no Chromium installed: `make browser` installs Debian's chromium package",
        allow_module_level=True,
    )

SIZE = (800, 600)
#: the 3-D canvas left of viser's control panel, where the camera puts the robots
CANVAS = (slice(180, 440), slice(140, 520))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def test_browser_shows_both_arms(tmp_path):
    from multiarm_sca.viz.app import ViewerOptions, serve

    scene = load_scene("panda-pair")
    viewer = serve(scene, ViewerOptions(), port=free_port())
    try:
        ready = viewer.server.get_clients
        with_robots = pixels(
            screenshot(viewer.url, tmp_path / "a.png", SIZE, ready=ready).read_bytes()
        )
        viewer.view.show_visual.value = False  # redraws without the meshes
        viewer.view.set_q(viewer.view.state.q)
        empty = pixels(screenshot(viewer.url, tmp_path / "b.png", SIZE, ready=ready).read_bytes())
    finally:
        viewer.stop()
    assert with_robots.shape == (SIZE[1], SIZE[0], 3)
    region_a, region_b = with_robots[CANVAS], empty[CANVAS]
    changed = np.abs(region_a - region_b).max(axis=2) > 40
    # the two arms cover a good part of the canvas, and nothing else differs
    assert changed.mean() > 0.04, f"only {changed.mean():.3f} of the canvas shows the robots"
    # both arms: robot pixels left and right of the middle between the bases
    cols = np.flatnonzero(changed.any(axis=0))
    assert cols.min() < changed.shape[1] * 0.4 and cols.max() > changed.shape[1] * 0.6
    # the background without robots is the light floor and grid
    assert region_b.mean() > 200


def test_browser_replays_an_exported_episode(tmp_path, capsys):
    from multiarm_sca.viz.app import ViewerOptions, serve

    argv = ["-q", "simulate", "--no-sca", "--scenario", "swap", "--episodes", "1"]
    assert main([*argv, "--duration", "1.0", "--jobs", "1", "--export", str(tmp_path)]) == 0
    capsys.readouterr()
    options = ViewerOptions(episode=str(tmp_path / "swap-0-nosca.npz"))  # first contact
    viewer = serve(load_scene("panda-pair"), options, port=free_port())
    try:
        replay, ready = viewer.replay, viewer.server.get_clients
        assert replay.ep.collided.any() and replay.frame == replay.ep.contact_starts()[0]
        # the arm meshes off (they hide the contact between the hands), key points and frames on
        viewer.view.show_visual.value = False
        replay.show(replay.frame, clearance=False)
        shown = pixels(screenshot(viewer.url, tmp_path / "a.png", SIZE, ready=ready).read_bytes())
        for h in [*replay.paths, *replay.contacts]:
            h.visible = False
        hidden = pixels(screenshot(viewer.url, tmp_path / "b.png", SIZE, ready=ready).read_bytes())
    finally:
        viewer.stop()

    # the hand paths are red where the arms are in contact, and the contact is marked in red
    def red(img):
        return (img[..., 0] > 170) & (img[..., 1] < 100) & (img[..., 2] < 100)

    assert (red(shown) & ~red(hidden)).sum() > 30
