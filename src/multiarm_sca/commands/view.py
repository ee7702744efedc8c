"""``multiarm-sca view``: the 3-D browser viewer (extra ``[viewer]``)."""

from __future__ import annotations

import argparse

from multiarm_sca.commands.arguments import bounded_int, json_object, numbers, usage

DESCRIPTION = """\
Open a scene in the browser (prints the URL): visual meshes, collision meshes coloured by
exact clearance, robot bases, task frames and key points, the closest checked geometry pairs
coloured by their exact distance, joint sliders with the exact label and (--model) Γ live.
--episode replays an npz written by `simulate --export DIR` (play/pause/scrub, targets, hand
paths red where in contact, Γ and clearance over time). --streamlines draws a linear DS
modulated around obstacles (--obstacle JSON, as in the modulation module) in 3-D.
--screenshot PATH opens the viewer in headless Chromium (`make browser`), saves a PNG and
exits (checked first: without Chromium it fails before serving). It opens at the scene's home
configuration (--q sets another); progress bars on stderr name what is being built and
the screenshot's stage. Needs the [viewer] extra: pip install 'multiarm-sca[viewer]'."""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "view",
        help="3-D browser viewer of scenes, Γ models, episodes and DS streamlines",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scene", nargs="?", default="panda-pair", help="scene name or TOML path")
    p.add_argument(
        "--model", action="append", default=[], metavar="M", help="Γ model file (repeatable)"
    )
    p.add_argument("--episode", metavar="NPZ", help="replay an episode from simulate --export")
    p.add_argument(
        "--frame",
        type=int,
        help="episode step shown first (negative: from the end; default the first contact)",
    )
    p.add_argument(
        "--q", type=numbers, help="configuration shown first: comma-separated joint values [rad]"
    )
    p.add_argument("--streamlines", action="store_true", help="draw modulated DS streamlines")
    p.add_argument(
        "--obstacle",
        action="append",
        type=json_object,
        default=[],
        metavar="JSON",
        help='streamline obstacle, e.g. \'{"type": "sphere", "center": [0.5, 0, 0.5], '
        '"radius": 0.1}\' (repeatable; implies --streamlines)',
    )
    p.add_argument("--attractor", metavar="X,Y,Z", help="attractor of the streamlines [m]")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument(
        "--port",
        type=bounded_int(0, 65535),
        default=8080,
        help="port (default 8080; next free if taken)",
    )
    p.add_argument("--screenshot", metavar="PNG", help="save a browser screenshot and exit")
    p.add_argument(
        "--size", default="1280x800", metavar="WxH", help="screenshot size [px] (default 1280x800)"
    )
    p.set_defaults(func=run)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        usage(f"--size must be WIDTHxHEIGHT, got '{text}'")
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        usage(f"--size must be within 64..8192 px per side, got '{text}'")
    return w, h


def run(args) -> int:
    import time

    import numpy as np

    from multiarm_sca.commands.arguments import check_host, check_length
    from multiarm_sca.outputs import check_output_file
    from multiarm_sca.scene import MultiarmScaError, load_scene
    from multiarm_sca.viz.errors import require_viser

    require_viser()
    from multiarm_sca.viz.app import ViewerOptions, serve
    from multiarm_sca.viz.streamlines import build_obstacles, parse_point

    size = _size(args.size)
    check_host(args.host)
    if args.screenshot:
        from multiarm_sca.viz.browser import require_browser

        check_output_file(args.screenshot, "--screenshot")
        require_browser()  # before the server starts: no Chromium, no screenshot
    try:  # the obstacles' and the attractor's own checks, before the server starts
        build_obstacles(args.obstacle)
        attractor = parse_point(args.attractor, "--attractor") if args.attractor else None
    except MultiarmScaError as exc:
        usage(str(exc))
    scene = load_scene(args.scene)
    q = None
    if args.q:
        check_length("--q", args.q, scene.n_active, f"scene '{scene.name}'")
        q = np.array(args.q)
        out = np.maximum(scene.lower - q, q - scene.upper)
        if (out > 0).any():
            j = int(np.argmax(out))
            usage(
                f"--q value {q[j]:g} of joint '{scene.joint_names[j]}' is outside its limits "
                f"[{scene.lower[j]:g}, {scene.upper[j]:g}]"
            )
    options = ViewerOptions(
        models=tuple(args.model),
        episode=args.episode,
        frame=args.frame,
        streamlines=args.streamlines or bool(args.obstacle),
        obstacles=tuple(args.obstacle),
        attractor=attractor,
        q=q,
    )
    viewer = serve(scene, options, host=args.host, port=args.port)
    print(f"viewer at {viewer.url}", flush=True)
    try:
        if args.screenshot:
            from multiarm_sca.viz.browser import screenshot

            path = screenshot(
                viewer.url, args.screenshot, size=size, ready=viewer.server.get_clients
            )
            print(f"screenshot {path}")
            return 0
        print("press Ctrl-C to stop", flush=True)
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.stop()
