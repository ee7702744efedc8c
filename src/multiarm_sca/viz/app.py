"""Assembles the viewer: a scene, optional Γ models, an episode replay and DS streamlines in one
viser server; :func:`serve` starts it and :func:`wait_until_drawn` tells when a browser has it."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from multiarm_sca.progress import progress
from multiarm_sca.scene import Scene
from multiarm_sca.viz.errors import ViewerError, require_viser


@dataclass
class ViewerOptions:
    """What to show.

    Attributes:
        models: Γ model files whose values are shown live.
        episode: an npz from ``simulate --export`` to replay.
        frame: the episode frame shown first (a step index; negative: from the end; None:
            the first contact if any, else 0).
        streamlines: draw modulated DS streamlines.
        obstacles: obstacle specs (JSON objects) for the streamlines (default: a sphere and a
            box between the arms).
        attractor: attractor of the DS [m, world] (default: beyond the obstacles).
        q: the configuration shown first (default: see ``start_configuration``).
    """

    models: Sequence[str] = ()
    episode: str | None = None
    frame: int | None = None
    streamlines: bool = False
    obstacles: Sequence[str] = ()
    attractor: np.ndarray | None = None
    q: np.ndarray | None = None


@dataclass
class Viewer:
    """A running viewer: the server, its scene view and, if any, the replay."""

    server: object
    view: object
    replay: object | None
    url: str

    def stop(self) -> None:
        if self.replay is not None:
            self.replay.close()  # type: ignore[attr-defined]
        self.server.stop()  # type: ignore[attr-defined]


def serve(scene: Scene, options: ViewerOptions, host: str = "127.0.0.1", port: int = 8080):
    """Start a viser server on ``host:port`` showing ``scene`` and what ``options`` asks.

    A progress bar on stderr (see :mod:`multiarm_sca.progress`) names the part being built:
    the meshes take seconds, an episode's contact markers and first frame more."""
    # the scene view's 4 parts, the first frame, and what options asks for
    parts = 5 + bool(options.models) + 2 * (options.episode is not None) + options.streamlines
    with progress(parts, "viewer", unit="step") as bar:
        return _serve(scene, options, host, port, bar)


def _serve(scene: Scene, options: ViewerOptions, host: str, port: int, bar) -> Viewer:
    viser = require_viser()
    from multiarm_sca.runtime import load_model
    from multiarm_sca.viz.scene_view import SceneView, model_label, start_configuration

    if options.models:
        bar.step(f"load {len(options.models)} model(s)")
    models = [(model_label(p, m), m) for p in options.models for m in [load_model(p, scene)]]
    if options.models:
        bar.advance()
    episode = None
    if options.episode is not None:
        from multiarm_sca.viz.replay import load_episode

        bar.step(f"load episode {options.episode}")
        episode = load_episode(options.episode, scene)
        bar.advance()
    try:
        server = viser.ViserServer(host=host, port=port, verbose=False)
    except OSError as exc:
        raise ViewerError(f"cannot serve on {host}:{port}: {exc}") from None
    try:
        view = SceneView(server, scene, models, expand_display=episode is None, bar=bar)
        replay = None
        if options.streamlines:
            bar.step("streamlines")
            add_streamlines(server, scene, options)
            bar.advance()
        if episode is not None:
            from multiarm_sca.viz.replay import EpisodeReplay

            bar.step(f"episode replay: {len(episode.contact_starts())} contact(s), plots")
            replay = EpisodeReplay(view, episode)
            bar.advance()
            k = options.frame
            if k is None:
                starts = episode.contact_starts()
                k = int(starts[0]) if len(starts) else 0
            elif k < 0:
                k = episode.n_steps + 1 + k
            bar.step(f"frame {k}: exact clearances")
            replay.slider.value = int(np.clip(k, 0, episode.n_steps))
            replay.show(int(replay.slider.value), clearance=True)
        else:
            bar.step("first configuration: exact clearances")
            q = start_configuration(scene) if options.q is None else scene.check_q(options.q)
            view.set_q(q, sliders=True)
        bar.advance()
    except BaseException:
        server.stop()
        raise
    shown = "localhost" if host in ("127.0.0.1", "0.0.0.0") else host
    return Viewer(server, view, replay, f"http://{shown}:{server.get_port()}")


def add_streamlines(server, scene: Scene, options: ViewerOptions) -> None:
    """Obstacles and the streamlines of ``LinearDS(attractor)`` modulated around them."""
    from multiarm_sca.runtime.modulation import Cuboid, LinearDS, ModulatedDS, Sphere
    from multiarm_sca.viz.streamlines import (
        build_obstacles,
        compute_streamlines,
        obstacle_mesh,
        seed_box,
        speed_colors,
    )

    bases = np.array([r.xyz for r in scene.spec.robots], dtype=float)
    mid = bases.mean(axis=0) + np.array([0.0, 0.0, 0.5])
    obstacles = build_obstacles(options.obstacles)
    if not obstacles:
        obstacles = [
            Sphere(mid + np.array([0.0, -0.1, 0.0]), 0.1),
            Cuboid(mid + np.array([0.05, 0.2, -0.1]), [0.08, 0.06, 0.12]),
        ]
    centres = np.array([o.center for o in obstacles])
    attractor = options.attractor
    if attractor is None:
        attractor = centres.mean(axis=0) + np.array([0.0, 0.45, 0.0])
    ds = ModulatedDS(LinearDS(attractor=attractor, gain=1.0, max_speed=0.5), obstacles)
    sl = compute_streamlines(ds, seed_box(centres, np.asarray(attractor, float)))
    col = np.repeat(speed_colors(sl.speed)[:, None], 2, axis=1)
    server.scene.add_line_segments(  # type: ignore[attr-defined]
        "/streamlines/lines", sl.points, col, thickness=2.0, thickness_units="screen"
    )
    for k, o in enumerate(obstacles):
        V, F = obstacle_mesh(o)
        server.scene.add_mesh_simple(  # type: ignore[attr-defined]
            f"/streamlines/obstacle{k}",
            V,
            F,
            color=(150, 160, 175),
            opacity=0.7,
            cast_shadow=False,
            receive_shadow=False,
        )
    server.scene.add_icosphere(  # type: ignore[attr-defined]
        "/streamlines/attractor", radius=0.02, color=(20, 20, 20), position=attractor
    )


def wait_until_drawn(viewer: Viewer, timeout: float = 60.0) -> bool:
    """Block until a browser client is connected (the scene is sent on connection)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if viewer.server.get_clients():  # type: ignore[attr-defined]
            return True
        time.sleep(0.1)
    return False
