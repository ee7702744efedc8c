"""The scene in the viewer: visual and collision meshes, bases, task frames, key points, the
checked geometry pairs coloured by exact clearance, joint sliders, Γ and the exact label."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from multiarm_sca.scene import Scene
from multiarm_sca.scene.keypoints import existing_frame_id
from multiarm_sca.scene.urdf import rpy_to_matrix
from multiarm_sca.scene.visual import visual_geometry_model
from multiarm_sca.viz.clearance import ClearanceMeter, PairClearances, clearance_colors
from multiarm_sca.viz.meshes import geometry_mesh

#: colours of the arms (visual meshes are tinted with them, key points drawn in them)
ARM_COLORS = ((225, 228, 235), (255, 214, 170), (190, 220, 255), (210, 245, 200))
KEY_POINT_COLORS = ((40, 90, 200), (200, 90, 30), (120, 40, 160), (30, 140, 60))
#: closest geometry pairs drawn as lines by default
N_CLOSEST = 12


def wxyz(rotation: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation matrix."""
    x, y, z, w = pin.Quaternion(np.asarray(rotation, dtype=float)).coeffs()
    return np.array([w, x, y, z])


@dataclass
class State:
    """What the viewer shows for one configuration."""

    q: np.ndarray
    clearances: PairClearances | None
    gammas: list[tuple[str, float]]
    collided: bool


class SceneView:
    """One scene in a viser server (see the module doc). :meth:`set_q` moves everything.

    Args:
        server: a ``viser.ViserServer``.
        scene: the scene.
        models: ``(label, GammaModel)`` pairs whose Γ is shown live.
        n_closest: geometry pairs drawn as lines (the closest ones).
        expand_display: open the display options (closed under a replay, to leave room for
            its plots).
        bar: a :class:`~multiarm_sca.progress.Progress` whose steps name the parts being
            built (the visual meshes take seconds); None: none.
    """

    def __init__(
        self,
        server,
        scene: Scene,
        models: Sequence[tuple[str, object]] = (),
        n_closest: int = N_CLOSEST,
        expand_display: bool = True,
        bar=None,
    ):
        self.expand_display = expand_display
        from multiarm_sca.progress import Progress
        from multiarm_sca.sim.ground_truth import GroundTruth

        bar = bar or Progress(None, "", enabled=False)
        bar.step("visual geometry")
        self.server = server
        self.scene = scene
        self.models = list(models)
        self.n_closest = int(n_closest)
        self._lock = threading.Lock()
        self._data = scene.model.createData()
        self.visual = visual_geometry_model(scene)
        self._vdata = self.visual.createData()
        self._cdata = scene.geom_model.createData()
        self.meter = ClearanceMeter(scene)
        self.truth = GroundTruth(scene)
        self._suppress = False
        self.state: State | None = None
        bar.advance()
        server.scene.set_up_direction("+z")
        self._add_static()
        bar.step(f"{len(self.visual.geometryObjects)} visual meshes")
        self._visual = self._add_meshes(self.visual, "visual", tint=True)
        bar.advance()
        bar.step(f"{len(scene.geom_model.geometryObjects)} collision meshes")
        self._collision = self._add_meshes(scene.geom_model, "collision", tint=False)
        for h in self._collision:
            if h is not None:
                h.visible = False
        bar.advance()
        bar.step("frames, key points and controls")
        self._add_frames()
        self._add_gui()
        self._set_camera()
        bar.advance()

    # ------------------------------------------------------------------ building
    def _add_static(self) -> None:
        self.server.scene.add_grid(
            "/grid", width=3.0, height=3.0, cell_size=0.1, position=(0, 0, 0)
        )
        for robot in self.scene.spec.robots:
            R = rpy_to_matrix(robot.rpy)
            self.server.scene.add_frame(
                f"/bases/{robot.name}",
                axes_length=0.25,
                axes_radius=0.008,
                position=np.asarray(robot.xyz, dtype=float),
                wxyz=wxyz(R),
            )
            self.server.scene.add_label(
                f"/bases/{robot.name}/label", robot.name, position=(0.0, 0.0, -0.05)
            )

    def _arm_of_geometry(self, obj) -> int:
        robot = obj.name.split("/", 1)[0]
        joint = obj.parentJoint
        for a, arm in enumerate(self.scene.arms):
            names = {f"{arm.robot}/{j}" for j in arm.joints}
            j = joint
            while j > 0:
                if self.scene.model.names[j] in names:
                    return a
                j = self.scene.model.parents[j]
        owners = [a for a, arm in enumerate(self.scene.arms) if arm.robot == robot]
        return owners[0] if owners else -1

    def _add_meshes(self, gm: pin.GeometryModel, root: str, tint: bool) -> list:
        handles: list = []
        for obj in gm.geometryObjects:
            mesh = geometry_mesh(obj.geometry)
            if mesh is None:
                handles.append(None)
                continue
            V, F = mesh
            if tint:
                a = self._arm_of_geometry(obj)
                base = np.asarray(ARM_COLORS[a % len(ARM_COLORS)] if a >= 0 else (200, 200, 200))
                color = tuple(int(c) for c in base)
                opacity = None
            else:
                color, opacity = (170, 170, 170), 0.75
            handles.append(
                self.server.scene.add_mesh_simple(
                    f"/{root}/{obj.name}",
                    V,
                    F,
                    color=color,
                    opacity=opacity,
                    cast_shadow=False,
                    receive_shadow=False,
                )
            )
        return handles

    def _add_frames(self) -> None:
        sc = self.scene
        self._task = [
            self.server.scene.add_frame(
                f"/frames/{arm.name}/task", axes_length=0.08, axes_radius=0.005
            )
            for arm in sc.arms
        ]
        self._task_ids = [existing_frame_id(sc.model, arm.task_frame) for arm in sc.arms]
        self._point_ids = [
            existing_frame_id(sc.model, f) for arm in sc.arms for f in arm.feature_frames
        ]
        arm_of_point = [a for a, arm in enumerate(sc.arms) for _ in arm.feature_frames]
        self._point_colors = np.array(
            [KEY_POINT_COLORS[a % len(KEY_POINT_COLORS)] for a in arm_of_point], dtype=np.uint8
        )
        self._points = self.server.scene.add_point_cloud(
            "/key_points",
            np.zeros((len(self._point_ids), 3), np.float32),
            self._point_colors,
            point_size=0.03,
            point_shape="circle",
        )
        self._lines = None

    def _add_gui(self) -> None:
        gui, sc = self.server.gui, self.scene
        # medium (320 px): joint names on one line beside their sliders at 1280×800
        gui.configure_theme(control_width="medium", show_share_button=False)
        self.status = gui.add_markdown("")
        with gui.add_folder("Display", expand_by_default=self.expand_display):
            self.show_visual = gui.add_checkbox("visual meshes", True)
            self.show_collision = gui.add_checkbox("collision meshes (by clearance)", False)
            self.show_pairs = gui.add_checkbox("closest pairs", True)
            self.show_frames = gui.add_checkbox("frames and key points", True)
            self.n_pairs = gui.add_slider(
                "pairs drawn",
                1,
                len(sc.collision_pairs),
                1,
                min(self.n_closest, len(sc.collision_pairs)),
            )
        # one tab of sliders per arm: the panel then holds one arm's joints at a time and fits
        # an 800 px high window (14 or 21 sliders in one list do not)
        self.joint_folder = gui.add_folder("Joints")
        self.sliders: list = [None] * sc.n_active
        with self.joint_folder:
            tabs = gui.add_tab_group()
            for arm in sc.arms:
                with tabs.add_tab(arm.name):
                    for k in range(sc.n_active)[arm.index]:
                        self.sliders[k] = self._add_slider(k)
            home = gui.add_button("home")
            home.on_click(lambda _e: self.set_q(sc.home, sliders=True))

        def redraw(_e) -> None:
            if self.state is not None:
                self.set_q(self.state.q)

        for cb in (self.show_visual, self.show_collision, self.show_pairs, self.show_frames):
            cb.on_update(redraw)
        self.n_pairs.on_update(redraw)

    def _add_slider(self, k: int):
        """The slider of joint k: its name without the robot prefix (the tab names the arm),
        the limits marked at both ends to one decimal (six-digit marks overlap)."""
        sc = self.scene
        lo, hi = float(sc.lower[k]), float(sc.upper[k])
        s = self.server.gui.add_slider(
            slider_label(sc.joint_names[k]),
            lo,
            hi,
            0.001,
            float(np.clip(sc.home[k], lo, hi)),
            marks=((lo, mark_label(lo)), (hi, mark_label(hi))),
        )
        s.on_update(lambda _e: self._from_sliders())
        return s

    def _set_camera(self) -> None:
        bases = np.array([r.xyz for r in self.scene.spec.robots], dtype=float)
        centre = bases.mean(axis=0) + np.array([0.0, 0.0, 0.45])
        span = max(float(np.ptp(bases[:, :2], axis=0).max()), 0.8)
        # shifted to the right so that the scene sits left of the control panel
        centre = centre + np.array([0.3 * span, 0.0, 0.0])
        cam = self.server.initial_camera
        cam.look_at = tuple(centre)
        cam.position = tuple(centre + span * np.array([0.25, -1.6, 0.7]))
        cam.up = (0.0, 0.0, 1.0)

    # ------------------------------------------------------------------ updates
    def _from_sliders(self) -> None:
        if self._suppress:
            return
        self.set_q(np.array([s.value for s in self.sliders]))

    def evaluate(self, q: np.ndarray, clearance: bool = True) -> State:
        """Γ of every model, the exact label and (with ``clearance``) the pair distances at q."""
        q = self.scene.check_q(np.clip(q, self.scene.lower, self.scene.upper))
        gammas = [(label, float(m.gamma(q))) for label, m in self.models]  # type: ignore[attr-defined]
        return State(
            q=q,
            clearances=self.meter(q) if clearance else None,
            gammas=gammas,
            collided=self.truth.collided(q),
        )

    def set_q(
        self, q: np.ndarray, sliders: bool = False, clearance: bool = True, note: str = ""
    ) -> State:
        """Show configuration q (scene order): poses, clearance colours, Γ and label."""
        with self._lock:
            state = self.evaluate(q, clearance)
            self.state = state
            self._draw(state, note)
            if sliders:
                self._suppress = True
                try:
                    for s, v in zip(self.sliders, state.q, strict=True):
                        s.value = float(v)
                finally:
                    self._suppress = False
        return state

    def _draw(self, st: State, note: str) -> None:
        sc = self.scene
        qp = sc.to_pinocchio(st.q)
        pin.framesForwardKinematics(sc.model, self._data, qp)
        pin.updateGeometryPlacements(sc.model, self._data, self.visual, self._vdata)
        pin.updateGeometryPlacements(sc.model, self._data, sc.geom_model, self._cdata)
        with self.server.atomic():
            for handles, gd, on in (
                (self._visual, self._vdata, self.show_visual.value),
                (self._collision, self._cdata, self.show_collision.value),
            ):
                for k, h in enumerate(handles):
                    if h is None:
                        continue
                    h.visible = bool(on)
                    if on:
                        M = gd.oMg[k]
                        h.position = M.translation.copy()
                        h.wxyz = wxyz(M.rotation)
            if st.clearances is not None and self.show_collision.value:
                colors = clearance_colors(st.clearances.per_geometry)
                for h, c in zip(self._collision, colors, strict=True):
                    if h is not None:
                        h.color = tuple(int(v) for v in c)
            frames_on = bool(self.show_frames.value)
            for h, fid in zip(self._task, self._task_ids, strict=True):
                M = self._data.oMf[fid]
                h.visible = frames_on
                h.position = M.translation.copy()
                h.wxyz = wxyz(M.rotation)
            P = np.array([self._data.oMf[f].translation for f in self._point_ids], np.float32)
            self._points.points = P
            self._points.visible = frames_on
            self._draw_pairs(st)
        self.status.content = self.describe(st, note)

    def _draw_pairs(self, st: State) -> None:
        if self._lines is not None:
            self._lines.remove()
            self._lines = None
        if st.clearances is None or not self.show_pairs.value:
            return
        idx = st.clearances.closest(int(self.n_pairs.value))
        pts = st.clearances.points[idx].astype(np.float32)
        col = np.repeat(clearance_colors(st.clearances.distance[idx])[:, None], 2, axis=1)
        self._lines = self.server.scene.add_line_segments(
            "/pairs", pts, col, thickness=4.0, thickness_units="screen"
        )

    def describe(self, st: State, note: str = "") -> str:
        """The status panel (markdown): exact label, Γ of each model, clearance per arm pair."""
        sc = self.scene
        lines = [f"**{sc.name}** · {len(sc.collision_pairs)} checked geometry pairs"]
        if note:
            lines.append(note)
        label = "collided (−1)" if st.collided else "free (+1)"
        lines.append(f"exact label: **{label}**")
        for name, g in st.gammas:
            verdict = "free" if g > 1.0 else "collided"
            agree = "agrees with" if (g > 1.0) != st.collided else "differs from"
            agree = f", {agree} the label"
            lines.append(f"Γ {name} = **{g:.4f}** ({verdict}){agree}")
        if st.clearances is not None:
            for (a, b), d in st.clearances.per_arm_pair.items():
                lines.append(f"clearance {sc.arms[a].name}–{sc.arms[b].name}: **{100 * d:.1f} cm**")
            k = int(st.clearances.closest(1)[0])
            gm = sc.geom_model.geometryObjects
            i, j = sc.collision_pairs[k]
            lines.append(f"closest pair: {gm[i].name} – {gm[j].name}")
        return "  \n".join(lines)


def start_configuration(scene: Scene) -> np.ndarray:
    """Where the viewer starts: the scene's home configuration (``scene.home``, also what the
    "home" button shows)."""
    return np.asarray(scene.home, dtype=float).copy()


def slider_label(joint_name: str) -> str:
    """A joint's slider label: its name without the ``robot/`` prefix."""
    return joint_name.split("/", 1)[-1]


def mark_label(value: float) -> str:
    """A joint limit as a slider mark: one decimal, no ``-0.0``."""
    text = f"{value:.1f}"
    return "0.0" if text == "-0.0" else text


def model_label(path: str | Path, model) -> str:
    """Short label of a loaded model: its arms and file name."""
    arms = "–".join(getattr(model, "arms", ()))
    return f"{arms} ({Path(path).name})"
