"""Replay of a closed-loop episode exported by ``multiarm-sca simulate --export DIR``.

The npz holds (written and checked by ``multiarm_sca.sim.episode``): ``t`` (K,) [s], ``q``
(K + 1, n) [rad], ``hands`` and ``targets`` (K + 1, n_arms, 3) [m, world], ``gamma`` (K, n_pairs),
``collided`` (K,), ``clearance_t`` (M,) [s] and ``clearance`` (M, n_pairs) [m], ``dt`` [s]. Its
name ``<scenario>-<seed>-<sca|nosca>.npz`` names the episode, from which the obstacles of the
``obstacle`` scenario are rebuilt.
"""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from multiarm_sca.scene import Scene
from multiarm_sca.viz.errors import ViewerError

#: playback speeds offered (× real time)
SPEEDS = ("0.25", "0.5", "1", "2", "4")
#: frames per second of the playback
FPS = 25.0
#: width / height of the replay plots: both fit under the episode controls at 1280×800
PLOT_ASPECT = 2.4
#: contact markers drawn at most
MAX_CONTACT_MARKERS = 20
TARGET_COLORS = ((30, 110, 220), (230, 120, 20), (130, 60, 180), (40, 150, 70))


@dataclass
class EpisodeFile:
    """One exported episode (arrays as in the module doc)."""

    path: Path
    scenario: str | None
    seed: int | None
    sca: bool | None
    t: np.ndarray
    q: np.ndarray
    hands: np.ndarray
    targets: np.ndarray
    gamma: np.ndarray
    collided: np.ndarray
    clearance_t: np.ndarray
    clearance: np.ndarray
    dt: float

    @property
    def n_steps(self) -> int:
        return len(self.t)

    def time_of(self, k: int) -> float:
        """Time [s] of frame k (0: the start, k: after step k)."""
        return 0.0 if k == 0 else float(self.t[k - 1])

    def contact_starts(self) -> np.ndarray:
        """Frames (1-based step indices) at which a contact begins."""
        c = np.asarray(self.collided, dtype=bool)
        start = c & ~np.concatenate([[False], c[:-1]])
        return np.flatnonzero(start) + 1


def load_episode(path: str | Path, scene: Scene) -> EpisodeFile:
    """Read and check an exported episode against ``scene``.

    Raises:
        ViewerError: missing file or key, or arrays that do not fit the scene or each other.
    """
    from multiarm_sca.sim.episode import EpisodeFileError, read_episode_file

    path = Path(path)
    try:
        arr = read_episode_file(path, scene)  # every check of the file
    except EpisodeFileError as exc:
        raise ViewerError(str(exc)) from None
    m = re.fullmatch(r"(.+)-(\d+)-(sca|nosca)", path.stem)
    return EpisodeFile(
        path=path,
        scenario=m.group(1) if m else None,
        seed=int(m.group(2)) if m else None,
        sca=(m.group(3) == "sca") if m else None,
        t=arr["t"].astype(float),
        q=arr["q"].astype(float),
        hands=arr["hands"].astype(float),
        targets=arr["targets"].astype(float),
        gamma=arr["gamma"].astype(float),
        collided=arr["collided"].astype(bool),
        clearance_t=arr["clearance_t"].astype(float),
        clearance=arr["clearance"].astype(float),
        dt=float(arr["dt"].ravel()[0]),
    )


def episode_obstacles(scene: Scene, ep: EpisodeFile) -> list:
    """The spherical obstacles of the episode (rebuilt from its scenario and seed), or []."""
    if ep.scenario != "obstacle" or ep.seed is None:
        return []
    from multiarm_sca.sim.scenarios import ScenarioBuilder

    episode = ScenarioBuilder(scene, duration=float(ep.t[-1])).episode(ep.scenario, ep.seed)
    return list(episode.obstacles)


class EpisodeReplay:
    """Play/pause/scrub an episode in a :class:`~multiarm_sca.viz.scene_view.SceneView`: both
    arms moving, the targets, the hand paths (red where in contact), contact markers, Γ and
    clearance over time. The exact pair clearances are recomputed when paused."""

    def __init__(self, view, ep: EpisodeFile):
        self.view, self.ep = view, ep
        server, gui = view.server, view.server.gui
        self.frame = 0
        self.playing = False
        self._stop = threading.Event()
        view.joint_folder.visible = False
        self._add_paths()
        with gui.add_folder("Episode"):
            who = ep.path.name
            if ep.scenario is not None:
                mode = "with" if ep.sca else "without"
                who = f"{ep.scenario}, seed {ep.seed}, {mode} the constraint"
            n_contact = int(np.count_nonzero(ep.collided))
            gui.add_markdown(
                f"**{who}**  \n{ep.n_steps} steps of {1000 * ep.dt:g} ms, {n_contact} in contact"
            )
            self.slider = gui.add_slider("step", 0, ep.n_steps, 1, 0)
            self.play = gui.add_button("play / pause")
            self.speed = gui.add_dropdown("speed (× real time)", SPEEDS, initial_value="1")
            self.loop = gui.add_checkbox("loop", True)
        self._add_plots(gui)
        self.slider.on_update(lambda _e: self.show(int(self.slider.value)))
        self.play.on_click(lambda _e: self.toggle())
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        self._server = server

    # ------------------------------------------------------------------ drawing
    def _add_paths(self) -> None:
        ep, scene = self.ep, self.view.server.scene
        collided = np.concatenate([[False], ep.collided])  # per frame
        self.paths = []
        for a in range(ep.hands.shape[1]):
            P = ep.hands[:, a]
            seg = np.stack([P[:-1], P[1:]], axis=1).astype(np.float32)
            col = np.where(
                collided[1:, None], np.array([220, 40, 40]), np.array(TARGET_COLORS[a % 4])
            )
            path = scene.add_line_segments(
                f"/episode/path{a}",
                seg,
                np.repeat(col[:, None].astype(np.uint8), 2, axis=1),
                thickness=3.0,
                thickness_units="screen",
            )
            self.paths.append(path)
        # contacts: where the closest geometry pair touches at the first step of each contact
        self.contacts = []
        for n, k in enumerate(ep.contact_starts()[:MAX_CONTACT_MARKERS]):
            c = self.view.meter(ep.q[k])
            p = c.points[c.closest(1)[0]].mean(axis=0)
            self.contacts.append(
                scene.add_icosphere(
                    f"/episode/contact{n}",
                    radius=0.03,
                    color=(230, 30, 30),
                    position=p,
                    cast_shadow=False,
                    receive_shadow=False,
                )
            )
        self._targets = [
            scene.add_icosphere(
                f"/episode/target{a}",
                radius=0.025,
                color=TARGET_COLORS[a % 4],
                opacity=0.8,
                cast_shadow=False,
                receive_shadow=False,
            )
            for a in range(ep.targets.shape[1])
        ]
        for k, o in enumerate(episode_obstacles(self.view.scene, ep)):
            scene.add_icosphere(
                f"/episode/obstacle{k}",
                radius=float(o.radius),
                color=(150, 160, 175),
                opacity=0.6,
                position=np.asarray(o.centre, dtype=float),
                cast_shadow=False,
                receive_shadow=False,
            )

    def _add_plots(self, gui) -> None:
        import viser.uplot as uplot

        ep = self.ep
        pairs = [
            f"{self.view.scene.arms[a].name}–{self.view.scene.arms[b].name}"
            for a, b in self.view.scene.arm_pairs
        ]
        series = [uplot.Series(label="t [s]")]
        data = [ep.t]
        for p in range(ep.gamma.shape[1]):
            if not np.isfinite(ep.gamma[:, p]).any():
                continue  # recorded without a model
            series.append(uplot.Series(label=f"Γ {pairs[p] if p < len(pairs) else p}"))
            data.append(ep.gamma[:, p])
        series.append(uplot.Series(label="contact", stroke="red"))
        data.append(ep.collided.astype(float))
        linear = {"x": uplot.Scale(time=False)}
        gui.add_uplot(
            tuple(data),
            tuple(series),
            title="Γ and contact over time",
            aspect=PLOT_ASPECT,
            scales=linear,
        )
        cs = [uplot.Series(label="t [s]")]
        cdata = [ep.clearance_t]
        for p in range(ep.clearance.shape[1]):
            cs.append(uplot.Series(label=f"clearance {pairs[p] if p < len(pairs) else p} [m]"))
            cdata.append(ep.clearance[:, p])
        gui.add_uplot(
            tuple(cdata), tuple(cs), title="exact clearance [m]", aspect=PLOT_ASPECT, scales=linear
        )

    def show(self, k: int, clearance: bool | None = None) -> None:
        """Show frame k (0 … n_steps)."""
        ep = self.ep
        k = int(np.clip(k, 0, ep.n_steps))
        self.frame = k
        for a, h in enumerate(self._targets):
            h.position = ep.targets[k, a].copy()
        t = ep.time_of(k)
        note = f"t = {t:.3f} s (step {k} / {ep.n_steps})"
        if k > 0:
            if np.isfinite(ep.gamma[k - 1]).any():
                g = ", ".join(f"{v:.3f}" for v in ep.gamma[k - 1])
                note += f"  \nrecorded Γ: {g}"
            if ep.collided[k - 1]:
                note += "  \n**contact at this step**"
        if len(ep.clearance_t):
            m = int(np.argmin(np.abs(ep.clearance_t - t)))
            note += f"  \nrecorded clearance at {ep.clearance_t[m]:.3f} s: "
            note += ", ".join(f"{100 * v:.1f} cm" for v in ep.clearance[m])
        exact = (not self.playing) if clearance is None else clearance
        self.view.set_q(ep.q[k], clearance=exact, note=note)

    def toggle(self) -> None:
        self.playing = not self.playing
        if not self.playing:
            self.show(self.frame, clearance=True)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            time.sleep(1.0 / FPS)
            now = time.monotonic()
            if not self.playing:
                last = now
                continue
            steps = max(1, round((now - last) * float(self.speed.value) / self.ep.dt))
            last = now
            k = self.frame + steps
            if k > self.ep.n_steps:
                if not self.loop.value:
                    self.playing = False
                    self.show(self.ep.n_steps, clearance=True)
                    continue
                k = 0
            self.slider.value = k  # shows the frame through the slider's callback

    def close(self) -> None:
        self._stop.set()
