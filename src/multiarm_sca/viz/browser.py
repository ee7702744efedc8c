"""Screenshots of the viewer in headless Chromium (playwright driving the system's browser).

Chromium renders WebGL in software here (SwiftShader through ANGLE): no GPU is needed. The
browser is the distribution's package (``make browser`` installs Debian's ``chromium``);
playwright's own browser downloads are never used.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from multiarm_sca.files import write_bytes
from multiarm_sca.viz.errors import EXTRA_HINT, ViewerError

#: where to look for the browser, in order (``MULTIARM_SCA_CHROMIUM`` first)
CANDIDATES = ("chromium", "chromium-browser", "google-chrome")
#: flags that give headless Chromium a software WebGL context
GL_FLAGS = (
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--no-sandbox",
)
#: hides viser's notifications (e.g. "software WebGL rendering detected") in screenshots
HIDE_NOTIFICATIONS = ".mantine-Notifications-root { display: none !important; }"


#: what to do when no browser is found
BROWSER_HINT = (
    "run `make browser` (or `apt-get install chromium`), or set MULTIARM_SCA_CHROMIUM to the "
    "browser's path"
)


def require_browser() -> str:
    """The path of the Chromium that screenshots use, after checking that playwright is
    installed too; a :class:`ViewerError` naming what to install otherwise (checked before
    the viewer's server starts)."""
    env = os.environ.get("MULTIARM_SCA_CHROMIUM")
    exe = find_chromium()
    if exe is None and env:
        raise ViewerError(f"MULTIARM_SCA_CHROMIUM={env} is not a file: {BROWSER_HINT}")
    if exe is None:
        raise ViewerError(f"screenshots need Chromium, and none was found: {BROWSER_HINT}")
    try:
        import playwright.sync_api  # noqa: F401
    except ModuleNotFoundError:
        raise ViewerError(
            f"screenshots need playwright, from the [viewer] extra: {EXTRA_HINT}"
        ) from None
    return exe


def find_chromium() -> str | None:
    """Path of a Chromium executable, or None."""
    env = os.environ.get("MULTIARM_SCA_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(
    url: str,
    path: str | Path,
    size: tuple[int, int] = (1280, 800),
    timeout: float = 90.0,
    settle: float = 1.5,
    ready=None,
) -> Path:
    """Open ``url`` in headless Chromium and save a PNG once the page has stopped changing.

    Args:
        url: the viewer's address.
        path: PNG to write (its folder is created).
        size: viewport (width, height) [px].
        timeout: give up after this long [s].
        settle: the page counts as drawn when two screenshots this far apart [s] are equal.
        ready: optional callable; screenshots start once it returns True (e.g. the server has
            a connected client that received the scene).

    A progress bar on stderr (see :mod:`multiarm_sca.progress`) names the stage: browser
    start, page load, the scene's arrival, and the screenshots taken until two agree (WebGL
    in software takes seconds per frame).

    Raises:
        ViewerError: no browser, no playwright, or the page did not settle in time.
    """
    from multiarm_sca.progress import progress

    exe = require_browser()
    from playwright.sync_api import sync_playwright

    path = Path(path)
    deadline = time.monotonic() + timeout
    with progress(4, "screenshot", unit="step") as bar, sync_playwright() as p:
        bar.step("start Chromium")
        browser = p.chromium.launch(executable_path=exe, headless=True, args=list(GL_FLAGS))
        bar.advance()
        try:
            bar.step(f"load {url} at {size[0]}×{size[1]}")
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.goto(url, timeout=1000 * timeout)
            page.wait_for_selector("canvas", timeout=1000 * timeout)
            page.add_style_tag(content=HIDE_NOTIFICATIONS)
            bar.advance()
            bar.step("wait for the scene")
            while ready is not None and not ready():
                if time.monotonic() > deadline:
                    raise ViewerError(f"the viewer at {url} did not get ready in {timeout:g} s")
                time.sleep(0.2)
            bar.advance()
            bar.step("wait until the drawing settles: screenshot 1")
            last = page.screenshot(timeout=1000 * timeout)
            n = 1
            while True:
                time.sleep(settle)
                n += 1
                bar.step(f"wait until the drawing settles: screenshot {n}")
                shot = page.screenshot(timeout=1000 * timeout)
                if shot == last:
                    break
                if time.monotonic() > deadline:
                    raise ViewerError(f"the page at {url} kept changing for {timeout:g} s")
                last = shot
            bar.advance()
            write_bytes(path, shot)
        finally:
            browser.close()
    return path
