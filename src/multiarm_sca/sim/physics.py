"""The closed loop with rigid-body physics: the scene compiled into MuJoCo from the same URDFs,
each arm driven by its own joint servo, our controller commanding it at its control rate.

Model (:func:`compile_scene`):

* every robot of the scene is its own URDF read by MuJoCo (the scene's merged, prefixed URDF of
  that robot alone, absolute mesh paths) and attached with ``MjSpec.attach`` at the robot's base
  placement (``xyz``, ``rpy``), so body and joint names are the scene's ``robot/link``;
* the joints the scene locks (fingers, passive joints) are removed: their body is welded to its
  parent at the scene's fixed value;
* collision: MuJoCo collides the convex hulls of the URDF's collision meshes (STL and OBJ as
  they are; other formats such as DAE are read by coal's mesh loader and passed as vertices and
  faces). Only geoms of *different* arms collide (``contype``/``conaffinity`` one bit per arm),
  so within-arm and adjacent contacts are excluded; geoms that belong to no arm (a shared torso)
  do not collide;
* the URDF's inertials, its ``<dynamics>`` damping and friction as MuJoCo reads them, gravity
  −9.81 m/s² along z, the implicit-in-velocity integrator ``implicitfast`` at
  :attr:`PhysicsSettings.timestep` (1 ms).

The arm's own controller (one MuJoCo actuator per active joint, the servo of a position-
controlled arm that receives velocity commands):

    q_ref ← clip(q_ref + h·q̇_cmd, lower, upper)                (every physics step h)
    τ = K_p (q_ref − q) + K_d (q̇_cmd − q̇) + g(q),   |τ| ≤ effort (URDF ``<limit effort>``)

with g(q) the gravity torque (MuJoCo's ``gravcomp`` routed through the actuators,
``actuatorgravcomp``, so it counts against the effort limit as on a real drive). The gains are
the joint's own inertia times the servo bandwidth: ``K_p = m_i ω²``, ``K_d = 2 ζ m_i ω`` with
``m_i`` the diagonal of the joint-space inertia at the middle of the joint ranges, ω = 2π·25 Hz
and ζ = 1 (:class:`PhysicsSettings`): a critically damped servo about 50 times faster than the
task DS (3 /s); it follows the command to a fraction of a milliradian per tick (median), a few
milliradians where the command jumps and the drives saturate (measured: ``docs/physics.md``).

Our controller (:class:`PhysicsStepper`) runs every ``dt`` (1 kHz or 500 Hz: ``dt`` a whole
number of physics steps); it sees the true joint positions plus Gaussian encoder noise
(:attr:`PhysicsSettings.noise` [rad]) and, if its ``step`` accepts ``qdot_measured``, the
simulated joint velocities; its command reaches the servo ``latency`` control ticks later
(zero velocity before the first one arrives).

Contacts are counted twice per control tick: by MuJoCo (arm–arm geom contacts at penetration,
any physics step of the tick) and by the exact coal check of :mod:`.ground_truth` on the true q
at the end of the tick (the episode loops do that one, as in the kinematic loop).

Needs the ``physics`` extra (``mujoco``); the runtime never imports this module.
"""

from __future__ import annotations

import inspect
import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from multiarm_sca.scene import Scene
from multiarm_sca.sim.errors import SimulationError

#: mesh formats MuJoCo reads from file; others go through coal's loader
MUJOCO_MESH_FORMATS = (".stl", ".obj", ".msh")
#: |q̈| [rad/s²] below which a sample's sign does not count in the acceleration sign changes
ACCELERATION_DEADBAND = 0.5


def import_mujoco():
    """The ``mujoco`` module, or :class:`SimulationError` naming the extra."""
    try:
        import mujoco
    except ImportError as exc:
        raise SimulationError(
            f"the MuJoCo physics needs the [physics] extra (mujoco: {exc}); install it with: "
            "pip install 'multiarm-sca[physics]'"
        ) from None
    return mujoco


@dataclass(frozen=True)
class PhysicsSettings:
    """How the physics closed loop runs.

    Attributes:
        timestep: physics period h [s] (1 ms: a 1 kHz servo and simulation).
        latency: control ticks between a command's computation and its arrival at the servo
            (0, 1, 2...).
        noise: standard deviation of the encoder noise on the q our controller sees [rad].
        bandwidth: natural frequency of each joint servo [Hz].
        damping_ratio: the servo's damping ratio ζ.
        seed: seed of the encoder noise (an episode adds its own seed).
    """

    timestep: float = 0.001
    latency: int = 1
    noise: float = 0.0
    bandwidth: float = 25.0
    damping_ratio: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timestep) and self.timestep > 0):
            raise SimulationError(f"physics timestep must be > 0 [s], got {self.timestep}")
        if int(self.latency) != self.latency or self.latency < 0:
            raise SimulationError(f"latency must be a whole number of ticks >= 0: {self.latency}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise SimulationError(f"encoder noise must be >= 0 [rad], got {self.noise}")
        if not (self.bandwidth > 0 and self.damping_ratio > 0):
            raise SimulationError("servo bandwidth and damping ratio must be > 0")

    def substeps(self, dt: float) -> int:
        """Physics steps per control period ``dt`` [s], or :class:`SimulationError` if
        ``dt`` is not a whole number of them."""
        n = round(dt / self.timestep)
        if n < 1 or abs(n * self.timestep - dt) > 1e-9:
            raise SimulationError(
                f"the control period {dt:g} s is not a whole number of physics steps of "
                f"{self.timestep:g} s (use a control rate that divides {1 / self.timestep:g} Hz)"
            )
        return n


def _rpy_quat(rpy) -> np.ndarray:
    from multiarm_sca.scene.urdf import rpy_to_matrix

    mujoco = import_mujoco()
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(rpy_to_matrix(tuple(rpy)), dtype=float).ravel())
    return quat


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    mujoco = import_mujoco()
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return out


def _quat_rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    mujoco = import_mujoco()
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(quat, dtype=float))
    return out


def _robot_urdf(scene: Scene, robot) -> str:
    """The URDF of one robot of the scene alone (its own names, absolute mesh paths, at the
    origin; :func:`~multiarm_sca.scene.urdf.merge_urdfs` of the robot, prefix taken off again:
    ``MjSpec.attach`` puts it back on every element, meshes included), with MuJoCo's compiler
    options: keep every body, discard the visuals."""
    import dataclasses
    import xml.etree.ElementTree as ET

    from multiarm_sca.scene.urdf import WORLD, merge_urdfs

    alone = dataclasses.replace(
        scene.spec,
        robots=(dataclasses.replace(robot, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)),),
        arms=tuple(a for a in scene.spec.arms if a.robot == robot.name),
    )
    merged = merge_urdfs(alone)
    root = ET.fromstring(merged.xml)
    # the merge hangs the robot from its own world link: take that link and its mount off
    for el in list(root):
        child = el.find("child")
        if (el.tag == "link" and el.get("name") == WORLD) or (
            el.tag == "joint"
            and child is not None
            and child.get("link") == merged.roots[robot.name]
            and el.find("parent") is not None
            and el.find("parent").get("link") == WORLD  # type: ignore[union-attr]
        ):
            root.remove(el)
    prefix = f"{robot.name}/"
    for el in root.iter():
        for attr in ("name", "link", "joint"):
            value = el.get(attr)
            if value and value.startswith(prefix):
                el.set(attr, value[len(prefix) :])
    extra = ET.SubElement(root, "mujoco")
    ET.SubElement(
        extra,
        "compiler",
        {"strippath": "false", "fusestatic": "false", "discardvisual": "true"},
    )
    return ET.tostring(root, encoding="unicode")


def _inline_meshes(spec, where: str) -> None:
    """Meshes MuJoCo cannot read (DAE...) as vertices and faces read by coal's loader."""
    for mesh in spec.meshes:
        path = str(mesh.file)
        if not path or path.lower().endswith(MUJOCO_MESH_FORMATS):
            continue
        try:
            import coal

            bvh = coal.MeshLoader().load(path, np.ones(3))
            verts = np.asarray(bvh.vertices(), dtype=float).reshape(-1, 3)
            faces = np.empty((bvh.num_tris, 3), dtype=np.int32)
            for i in range(bvh.num_tris):
                tri = bvh.tri_indices(i)
                faces[i] = (tri[0], tri[1], tri[2])
        except Exception as exc:  # coal's loader raises RuntimeError/ValueError, or is missing
            raise SimulationError(
                f"{where}: MuJoCo cannot read mesh {path} and it could not be converted "
                f"({type(exc).__name__}: {' '.join(str(exc).split())})"
            ) from None
        mesh.file = ""
        mesh.uservert = verts.ravel().tolist()
        mesh.userface = faces.ravel().tolist()


def _weld_locked_joints(spec, active: set[str], fixed: dict[str, float]) -> None:
    """Remove every joint the scene locks; its body stays at the scene's fixed value."""
    mujoco = import_mujoco()
    removed = []
    for joint in list(spec.joints):
        if joint.name in active:
            continue
        value = float(fixed.get(joint.name, 0.0))
        body = joint.parent
        if value:
            quat = np.asarray(body.quat, dtype=float)
            axis = np.asarray(joint.axis, dtype=float)
            axis = axis / np.linalg.norm(axis)
            if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
                body.pos = np.asarray(body.pos) + _quat_rotate(quat, value * axis)
            elif joint.type == mujoco.mjtJoint.mjJNT_HINGE:
                rot = np.empty(4)
                mujoco.mju_axisAngle2Quat(rot, axis, value)
                p = np.asarray(joint.pos, dtype=float)
                body.pos = np.asarray(body.pos) + _quat_rotate(quat, p - _quat_rotate(rot, p))
                body.quat = _quat_mul(quat, rot)
        removed.append(joint.name)
        spec.delete(joint)
    gone = set(removed)
    for eq in list(spec.equalities):  # mimic couplings of removed joints
        if eq.name1 in gone or eq.name2 in gone:
            spec.delete(eq)


class PhysicsModel:
    """The scene compiled into MuJoCo (see the module docstring).

    Attributes:
        scene: the scene.
        model: the ``mujoco.MjModel``.
        qpos_adr, dof_adr: (n_active,) where each scene joint (scene order) is in ``qpos`` and
            ``qvel``.
        actuator: (n_active,) the actuator of each scene joint.
        kp, kd: (n_active,) servo gains [N·m/rad], [N·m·s/rad].
        effort: (n_active,) effort limits [N·m] (URDF).
        geom_arm: (ngeom,) the arm of each geom (−1: none).
        task_bodies: the MuJoCo body of each arm's task frame (−1 if the frame is not a link).
    """

    def __init__(self, scene: Scene, settings: PhysicsSettings | None = None):
        mujoco = import_mujoco()
        self.scene = scene
        self.settings = s = settings or PhysicsSettings()
        active = set()
        joint_of = []
        for arm in scene.arms:
            for j in arm.joints:
                active.add(f"{arm.robot}/{j}")
                joint_of.append(f"{arm.robot}/{j}")
        arm_of_robot: dict[str, list[int]] = {}
        for a, arm in enumerate(scene.arms):
            arm_of_robot.setdefault(arm.robot, []).append(a)
        # the arm of each link that has collision geometry, from the scene's own ownership
        link_arm: dict[str, int] = {}
        for k, g in enumerate(scene.geom_model.geometryObjects):
            link = scene.model.frames[g.parentFrame].name
            link_arm[link] = int(scene.geometry_owner[k])

        world = mujoco.MjSpec()
        world.compiler.degree = False
        world.option.timestep = s.timestep
        world.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        for robot in scene.spec.robots:
            where = f"scene '{scene.name}', robot '{robot.name}' ({robot.urdf})"
            try:
                child = mujoco.MjSpec.from_string(_robot_urdf(scene, robot))
            except ValueError as exc:
                raise SimulationError(f"{where}: MuJoCo cannot read the URDF: {exc}") from None
            _inline_meshes(child, where)
            frame = world.worldbody.add_frame(
                pos=np.asarray(robot.xyz, dtype=float), quat=_rpy_quat(robot.rpy)
            )
            world.attach(child, frame=frame, prefix=f"{robot.name}/")
        _weld_locked_joints(world, active, scene.fixed_values)
        n_arms = len(scene.arms)
        if n_arms > 30:
            raise SimulationError(f"scene '{scene.name}': at most 30 arms collide in MuJoCo")
        every = (1 << n_arms) - 1
        for body in world.bodies:
            body.gravcomp = 1.0
            robot = body.name.split("/", 1)[0]
            arms = arm_of_robot.get(robot, [])
            owner = link_arm.get(body.name, arms[0] if len(arms) == 1 else -1)
            for geom in body.geoms:
                geom.margin = 0.0
                geom.gap = 0.0
                if owner < 0:
                    geom.contype, geom.conaffinity = 0, 0
                else:
                    geom.contype, geom.conaffinity = 1 << owner, every & ~(1 << owner)
        effort = scene.model.effortLimit[scene.order.perm]
        for name, tau in zip(joint_of, effort, strict=True):
            joint = world.joint(name)
            joint.actgravcomp = True
            if tau > 0:
                joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
                joint.actfrcrange = [-float(tau), float(tau)]
            act = world.add_actuator()
            act.name = f"servo:{name}"
            act.target = name
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            act.gainprm[0] = 1.0
            act.biasprm[:3] = [0.0, -1.0, -1.0]
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        try:
            self.model = m = world.compile()
        except ValueError as exc:
            raise SimulationError(
                f"scene '{scene.name}': MuJoCo cannot compile it: {exc}"
            ) from None
        self.spec = world
        self.qpos_adr = np.array([m.jnt_qposadr[m.joint(n).id] for n in joint_of], dtype=np.intp)
        self.dof_adr = np.array([m.jnt_dofadr[m.joint(n).id] for n in joint_of], dtype=np.intp)
        self.actuator = np.array([m.actuator(f"servo:{n}").id for n in joint_of], dtype=np.intp)
        if m.nv != scene.n_active:
            raise SimulationError(
                f"scene '{scene.name}': MuJoCo kept {m.nv} joints, the scene has "
                f"{scene.n_active} active joints"
            )
        self.effort = np.asarray(effort, dtype=float)
        self.geom_arm = np.full(m.ngeom, -1, dtype=int)
        for g in range(m.ngeom):
            ct = int(m.geom_contype[g])
            if ct:
                self.geom_arm[g] = ct.bit_length() - 1
        self.task_bodies = []
        for arm in scene.arms:
            self.task_bodies.append(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, arm.task_frame))
        # servo gains from the joint-space inertia at the middle of the ranges
        data = mujoco.MjData(m)
        self.set_state(data, 0.5 * (scene.lower + scene.upper))
        mass = np.empty(m.nv)
        unit, column = np.zeros(m.nv), np.empty(m.nv)
        for i, dof in enumerate(self.dof_adr):
            unit[:] = 0.0
            unit[dof] = 1.0
            mujoco.mj_mulM(m, data, column, unit)
            mass[i] = column[dof]
        w = 2.0 * math.pi * s.bandwidth
        self.kp = mass * w * w
        self.kd = 2.0 * s.damping_ratio * mass * w
        m.actuator_gainprm[self.actuator, 0] = self.kp
        m.actuator_biasprm[self.actuator, 1] = -self.kp
        m.actuator_biasprm[self.actuator, 2] = -self.kd

    def __reduce__(self):
        return (PhysicsModel, (self.scene, self.settings))

    def new_data(self):
        """A fresh ``mujoco.MjData``."""
        return import_mujoco().MjData(self.model)

    def set_state(self, data, q: np.ndarray, qdot: np.ndarray | None = None) -> None:
        """Put the scene configuration q [rad] (and velocities [rad/s], default 0) into
        ``data`` and run the forward pass."""
        mujoco = import_mujoco()
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.qpos_adr] = q
        data.qvel[self.dof_adr] = 0.0 if qdot is None else qdot
        mujoco.mj_forward(self.model, data)

    def q(self, data) -> np.ndarray:
        """The scene configuration (n_active,) [rad] in ``data``."""
        return np.asarray(data.qpos)[self.qpos_adr].copy()

    def qdot(self, data) -> np.ndarray:
        """The joint velocities (n_active,) [rad/s] in ``data``."""
        return np.asarray(data.qvel)[self.dof_adr].copy()

    def arm_contacts(self, data) -> int:
        """Contacts between geoms of different arms at penetration (distance ≤ 0) in
        ``data`` (those of its last collision pass)."""
        n = 0
        arm = self.geom_arm
        for i in range(data.ncon):
            c = data.contact[i]
            a, b = arm[c.geom1], arm[c.geom2]
            if a >= 0 and b >= 0 and a != b and c.dist <= 0.0:
                n += 1
        return n


def accepts_measured_velocity(controller: Any) -> bool:
    """Whether ``controller.step`` takes the measured joint velocities (``qdot_measured``)."""
    step = getattr(controller, "step", None)
    if step is None:
        return False
    try:
        params = inspect.signature(step).parameters
    except (TypeError, ValueError):
        return False
    return "qdot_measured" in params


def motion_metrics(qdot: np.ndarray, dt: float) -> dict[str, float]:
    """Smoothness of a joint-velocity trajectory (K, n) sampled every ``dt`` [s]:
    ``peak_acceleration`` max |q̈| [rad/s²], ``peak_jerk`` max |q⃛| [rad/s³] (finite
    differences), ``sign_changes`` sign changes of q̈ per joint per second (samples with
    |q̈| < :data:`ACCELERATION_DEADBAND` do not count)."""
    qdot = np.asarray(qdot, dtype=float)
    if qdot.ndim != 2 or len(qdot) < 3:
        return {"peak_acceleration": 0.0, "peak_jerk": 0.0, "sign_changes": 0.0}
    acc = np.diff(qdot, axis=0) / dt
    jerk = np.diff(acc, axis=0) / dt
    changes = 0
    for j in range(acc.shape[1]):
        a = acc[:, j]
        s = np.sign(a[np.abs(a) >= ACCELERATION_DEADBAND])
        changes += int(np.count_nonzero(s[1:] != s[:-1]))
    duration = len(qdot) * dt
    return {
        "peak_acceleration": float(np.abs(acc).max()),
        "peak_jerk": float(np.abs(jerk).max()),
        "sign_changes": changes / (acc.shape[1] * duration),
    }


class PhysicsStepper:
    """The closed-loop step of :class:`~multiarm_sca.sim.stepper.ClosedLoopStepper` on the
    MuJoCo simulation (same ``advance``), with :meth:`reset` to start an episode.

    Args:
        scene: the scene.
        controller: an object with ``step(q, xdot_des)`` (and optionally ``qdot_measured=``)
            returning a result with ``qdot``.
        dt: control period [s]; a whole number of physics steps.
        settings: the :class:`PhysicsSettings` (latency, noise, servo).
        physics: the compiled :class:`PhysicsModel` (built here if None; share one between
            steppers of the same scene and settings).
    """

    def __init__(
        self,
        scene: Scene,
        controller: Any,
        dt: float,
        settings: PhysicsSettings | None = None,
        physics: PhysicsModel | None = None,
    ):
        self.scene = scene
        self.controller = controller
        self.settings = s = settings or (physics.settings if physics else PhysicsSettings())
        self.physics = physics or PhysicsModel(scene, s)
        self.dt = float(dt)
        self.substeps = self.physics.settings.substeps(self.dt)
        self._measured_qdot = accepts_measured_velocity(controller)
        self.data = self.physics.new_data()
        self._lower, self._upper = scene.lower, scene.upper
        self._started = False
        self.reset(np.clip(np.zeros(scene.n_active), scene.lower, scene.upper))
        self._started = False

    def reset(self, q0: np.ndarray, seed: int | None = None) -> None:
        """Start an episode at rest at q0 [rad]: the servo's reference at q0, the latency
        queue full of zero commands, the encoder noise seeded with ``settings.seed + seed``."""
        s = self.settings
        q0 = np.asarray(q0, dtype=float)
        self.physics.set_state(self.data, q0)
        self._ref = q0.copy()
        n = self.scene.n_active
        self._queue: deque[np.ndarray] = deque(np.zeros(n) for _ in range(int(s.latency)))
        self._rng = np.random.default_rng([s.seed, 0 if seed is None else int(seed)])
        self.contact_ticks = 0
        self.contacts = 0
        self.max_tracking_error = 0.0
        self.saturated_ticks = 0
        self._qdot: list[np.ndarray] = []
        self._cmd: list[np.ndarray] = []
        self._started = True

    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        """What our controller sees now: (q + encoder noise [rad], q̇ [rad/s])."""
        q = self.physics.q(self.data)
        if self.settings.noise > 0:
            q = q + self._rng.normal(0.0, self.settings.noise, q.shape)
        return q, self.physics.qdot(self.data)

    def advance(
        self, q: np.ndarray, xdot_des: np.ndarray, joint: bool = False
    ) -> tuple[np.ndarray, Any, float]:
        """One control period: ``(true q at its end [rad], result of the controller's step,
        wall time of the step call [s])``; ``joint``: a joint command, filtered. ``q`` starts the
        episode if :meth:`reset` was not called; otherwise the simulation's own state is used
        (the true q)."""
        if not self._started:
            self.reset(q)
        mujoco = import_mujoco()
        ph, data = self.physics, self.data
        q_meas, qd_meas = self.measured()
        t0 = time.perf_counter()
        call = self.controller.filter if joint else self.controller.step
        if self._measured_qdot:
            res = call(q_meas, xdot_des, qdot_measured=qd_meas)
        else:
            res = call(q_meas, xdot_des)
        latency = time.perf_counter() - t0
        cmd = np.asarray(res.qdot, dtype=float).copy()
        self._queue.append(cmd)
        applied = self._queue.popleft()
        h = ph.model.opt.timestep
        ratio = ph.kd / ph.kp
        touched = False
        for _ in range(self.substeps):
            self._ref = np.clip(self._ref + h * applied, self._lower, self._upper)
            data.ctrl[ph.actuator] = self._ref + ratio * applied
            mujoco.mj_step(ph.model, data)
            n = ph.arm_contacts(data)
            if n:
                touched = True
                self.contacts += n
        q_true = ph.q(data)
        qd_true = ph.qdot(data)
        self.contact_ticks += touched
        self.max_tracking_error = max(
            self.max_tracking_error, float(np.abs(self._ref - q_true).max())
        )
        force = np.asarray(data.qfrc_actuator)[ph.dof_adr]
        if np.any(np.abs(force) >= ph.effort * (1 - 1e-6)):
            self.saturated_ticks += 1
        self._qdot.append(qd_true)
        self._cmd.append(cmd)
        return np.clip(q_true, self._lower, self._upper), res, latency

    def summary(self) -> dict[str, Any]:
        """The physics part of an episode summary: MuJoCo contacts (ticks with any arm–arm
        contact, and contacts over all physics steps), largest servo tracking error [rad],
        ticks at an effort limit, and :func:`motion_metrics` of the simulated joint
        velocities (``sim_*``) and of the commanded ones (``cmd_*``)."""
        out: dict[str, Any] = {
            "mujoco_collided": self.contact_ticks > 0,
            "mujoco_contact_steps": int(self.contact_ticks),
            "mujoco_contacts": int(self.contacts),
            "max_tracking_error": self.max_tracking_error,
            "saturated_steps": int(self.saturated_ticks),
        }
        for prefix, values in (("sim", self._qdot), ("cmd", self._cmd)):
            arr = np.asarray(values) if values else np.zeros((0, self.scene.n_active))
            for k, v in motion_metrics(arr, self.dt).items():
                out[f"{prefix}_{k}"] = v
        return out
