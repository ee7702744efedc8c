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


#: boxes [left, top, right, bottom] of the visible slider labels, limit marks and buttons
LAYOUT_JS = """() => {
  const shown = e => e.offsetParent !== null && e.getBoundingClientRect().width > 0;
  const box = e => {
    const r = e.getBoundingClientRect();
    return [r.left, r.top, r.right, r.bottom];
  };
  const marks = [...document.querySelectorAll('.mantine-Slider-markLabel')].filter(shown).map(box);
  const labels = [];
  for (const s of [...document.querySelectorAll('.mantine-Slider-root')].filter(shown)) {
    let row = s.parentElement;
    while (row && !row.querySelector('label')) row = row.parentElement;
    const l = row && row.querySelector('label');
    if (l) labels.push([l.innerText, box(l)]);
  }
  const buttons = [...document.querySelectorAll('button')].filter(shown)
    .map(b => [b.innerText, box(b)]);
  return {marks, labels, buttons, width: window.innerWidth, height: window.innerHeight};
}"""


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def test_browser_layout_fits_1280x800():
    """At 1280×800 the joint sliders of each arm (one tab per arm) and the home button lie
    inside the window, each joint name on one line, and no slider mark overlaps another mark
    or a label."""
    from playwright.sync_api import sync_playwright

    from multiarm_sca.viz.app import ViewerOptions, serve
    from multiarm_sca.viz.browser import GL_FLAGS
    from multiarm_sca.viz.scene_view import slider_label

    scene = load_scene("panda-pair")
    viewer = serve(scene, ViewerOptions(), port=free_port())
    layouts = {}
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=find_chromium(), headless=True, args=list(GL_FLAGS)
            )
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(viewer.url, timeout=120_000)
                page.wait_for_selector(".mantine-Slider-root", timeout=120_000)
                for arm in scene.arms:
                    page.get_by_role("tab", name=arm.name).click()
                    page.wait_for_timeout(500)
                    layouts[arm.name] = page.evaluate(LAYOUT_JS)
            finally:
                browser.close()
    finally:
        viewer.stop()
    for arm in scene.arms:
        lay = layouts[arm.name]
        names = [slider_label(scene.joint_names[k]) for k in range(scene.n_active)[arm.index]]
        labels = dict(lay["labels"])
        assert set(names) <= set(labels), (arm.name, sorted(labels))
        home = [b for text, b in lay["buttons"] if text.strip() == "home"]
        assert len(home) == 1
        boxes = [labels[n] for n in names] + home
        inside = [0 <= b[0] and b[2] <= lay["width"] and 0 <= b[1] and b[3] <= lay["height"]
                  for b in boxes]  # fmt: skip
        assert all(inside), (arm.name, boxes)
        heights = [b[3] - b[1] for b in labels.values()]
        assert max(heights) < 1.5 * min(heights), f"a joint name wraps: {heights}"
        marks = lay["marks"]
        assert len(marks) >= 2 * len(names)
        for i, m in enumerate(marks):
            assert not any(_overlap(m, o) for o in marks[i + 1 :]), ("marks overlap", m)
            assert not any(_overlap(m, b) for b in labels.values()), ("mark on a label", m)
