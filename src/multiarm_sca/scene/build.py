"""Building the Pinocchio model of a scene: the merged URDFs, the active joints in scene order,
the locked joints at their fixed values, and the arms."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.fixed import check_fixed_value
from multiarm_sca.scene.joints import JointOrder
from multiarm_sca.scene.spec import SceneSpec
from multiarm_sca.scene.urdf import SEP, MergedUrdf, merge_urdfs, prefixed


@dataclass(frozen=True)
class Arm:
    """One arm of a scene.

    Attributes:
        name: arm name (``left``).
        robot: the robot (URDF) it belongs to.
        joints: its active joint names, unprefixed, in scene order.
        index: slice of the scene joint vector that holds its joints.
        task_frame: prefixed name of the frame the controller moves.
        feature_frames: prefixed names of its key-point frames (empty: chosen automatically).
    """

    name: str
    robot: str
    joints: tuple[str, ...]
    index: slice
    task_frame: str
    feature_frames: tuple[str, ...]


@dataclass(frozen=True)
class BuiltModel:
    """The reduced Pinocchio model of a scene and what identifies its parts.

    Attributes:
        model, geom_model: the reduced model (inactive joints locked) and its collision
            geometry (no pairs yet).
        xml: the merged URDF.
        meshes: the mesh files of each robot.
        roots: the root link of each robot.
        urdf_hashes: SHA-256 of each robot's URDF (of its expansion for ``.xacro``).
        fixed_values: value of every locked 1-DoF joint (prefixed name) [rad or m].
        arms: the arms in scene order.
        joint_names: ``arm/joint`` names of q.
        order: scene order ↔ Pinocchio order.
        lower, upper, velocity: position [rad or m] and velocity limits of q, scene order.
        joint_arm: (njoints,) the arm each Pinocchio joint moves with (−1: none).
    """

    model: pin.Model
    geom_model: pin.GeometryModel
    xml: str
    meshes: dict[str, list[Path]]
    roots: dict[str, str]
    urdf_hashes: dict[str, str]
    fixed_values: dict[str, float]
    arms: list[Arm]
    joint_names: list[str]
    order: JointOrder
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    joint_arm: np.ndarray


def build_model(spec: SceneSpec) -> BuiltModel:
    """Merge the robots of ``spec``, lock every joint that no arm moves, and order q.

    Raises:
        SceneError: Pinocchio cannot build the merged model, or an arm, joint or fixed value
            of the spec does not fit it.
    """
    merged = merge_urdfs(spec)
    xml, meshes, roots = merged.xml, merged.meshes, merged.roots
    full, geom_full = _build_pinocchio(spec, merged)
    active = _active_joints(spec, full)
    _check_mimic(spec, merged, active)
    lock, q_ref = _locked_joints(spec, full, active, merged.mimic)
    fixed_values = {
        full.names[j]: float(q_ref[full.joints[j].idx_q]) for j in lock if full.joints[j].nq == 1
    }
    model, geom_model = pin.buildReducedModel(full, geom_full, lock, q_ref)

    joint_names: list[str] = []
    perm = []
    arms: list[Arm] = []
    start = 0
    for arm in spec.arms:
        for j in arm.joints:
            jid = model.getJointId(prefixed(arm.robot, j))
            perm.append(model.joints[jid].idx_q)
            joint_names.append(f"{arm.name}{SEP}{j}")
        arms.append(
            Arm(
                name=arm.name,
                robot=arm.robot,
                joints=arm.joints,
                index=slice(start, start + len(arm.joints)),
                task_frame=prefixed(arm.robot, arm.task_frame),
                feature_frames=tuple(prefixed(arm.robot, f) for f in arm.feature_frames or ()),
            )
        )
        start += len(arm.joints)
    assert model.nq == len(active) == model.nv
    order = JointOrder(np.asarray(perm, dtype=np.intp))
    lower = model.lowerPositionLimit[order.perm].copy()
    upper = model.upperPositionLimit[order.perm].copy()
    velocity = model.velocityLimit[order.perm].copy()
    if np.any(lower > upper) or not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise SceneError(f"scene '{spec.name}': active joints need finite position limits")
    slow = np.flatnonzero(~(np.isfinite(velocity) & (velocity > 0)))  # NaN fails too
    if slow.size:
        k = int(slow[0])
        owner = next(a for a in arms if a.index.start <= k < a.index.stop)
        robot = next(r for r in spec.robots if r.name == owner.robot)
        raise SceneError(
            f"{robot.urdf}: active joint '{joint_names[k].split(SEP, 1)[1]}' of arm "
            f"'{owner.name}' has velocity limit {velocity[k]:g}; the controller needs a finite "
            "<limit velocity> > 0 [rad/s or m/s]"
        )
    return BuiltModel(
        model=model,
        geom_model=geom_model,
        xml=xml,
        meshes=meshes,
        roots=roots,
        urdf_hashes=merged.urdf_hashes,
        fixed_values=fixed_values,
        arms=arms,
        joint_names=joint_names,
        order=order,
        lower=lower,
        upper=upper,
        velocity=velocity,
        joint_arm=_joint_arms(spec, model),
    )


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _build_pinocchio(spec: SceneSpec, merged: MergedUrdf) -> tuple[pin.Model, pin.GeometryModel]:
    """The full model and collision geometry of the merged URDF; on failure, one line naming
    the robot file (and the mesh) Pinocchio or the mesh loader refused."""
    from multiarm_sca.scene.quiet import c_stderr_silenced

    try:
        with c_stderr_silenced("the URDF parser") as printed:  # urdfdom prints errors there
            full = pin.buildModelFromXML(merged.xml)
    except (RuntimeError, ValueError) as exc:
        reason = next((p for p in printed if p.startswith("Error:")), "")  # urdfdom's first
        raise SceneError(
            f"Pinocchio cannot build scene '{spec.name}' "
            f"({', '.join(str(r.urdf) for r in spec.robots)}): {_one_line(exc)}"
            + (f" ({reason.removeprefix('Error:').strip()})" if reason else "")
        ) from None
    try:
        with c_stderr_silenced("the URDF parser"):
            geom = pin.buildGeomFromUrdfString(full, merged.xml, pin.GeometryType.COLLISION)
    except (RuntimeError, ValueError) as exc:
        import coal

        for robot in spec.robots:
            for path in merged.meshes[robot.name]:
                try:
                    coal.MeshLoader().load(str(path), np.ones(3))
                except (RuntimeError, ValueError) as mesh_exc:
                    raise SceneError(
                        f"{robot.urdf}: cannot load mesh {path}: {_one_line(mesh_exc)}"
                    ) from None
        raise SceneError(
            f"Pinocchio cannot build the collision geometry of scene '{spec.name}': "
            f"{_one_line(exc)}"
        ) from None
    return full, geom


def _check_mimic(spec: SceneSpec, merged: MergedUrdf, active: list[str]) -> None:
    """A mimic joint follows another joint: it cannot be active, nor mimic an active one (the
    locked model would not follow it)."""
    urdf = {r.name: r.urdf for r in spec.robots}
    for joint, (source, _, _) in merged.mimic.items():
        robot, name = joint.split(SEP, 1)
        if joint in active:
            raise SceneError(
                f"{urdf[robot]}: joint '{name}' mimics '{source.split(SEP, 1)[1]}' and cannot "
                "be an active joint of an arm"
            )
        if source in active:
            raise SceneError(
                f"{urdf[robot]}: joint '{name}' mimics the active joint "
                f"'{source.split(SEP, 1)[1]}'; list only unmimicked joints as active"
            )


def _active_joints(spec: SceneSpec, full: pin.Model) -> list[str]:
    """Prefixed names of the arms' joints, scene order (checked: exist, 1-DoF, listed once)."""
    robots = {r.name: r for r in spec.robots}
    active: list[str] = []
    for arm_spec in spec.arms:
        for jn in arm_spec.joints:
            pj = prefixed(arm_spec.robot, jn)
            if not full.existJointName(pj):
                raise SceneError(
                    f"scene '{spec.name}': arm '{arm_spec.name}' has no joint '{jn}' in "
                    f"{robots[arm_spec.robot].urdf.name}"
                )
            jm = full.joints[full.getJointId(pj)]
            if jm.nq != 1 or jm.nv != 1:
                raise SceneError(
                    f"scene '{spec.name}': joint '{jn}' has nq={jm.nq}; only 1-DoF revolute "
                    "or prismatic joints can be active"
                )
            active.append(pj)
    if len(set(active)) != len(active):
        twice = next(j for j in active if active.count(j) > 1)
        raise SceneError(
            f"scene '{spec.name}': joint '{twice}' is listed twice (in one or two arms)"
        )
    return active


def _locked_joints(
    spec: SceneSpec,
    full: pin.Model,
    active: list[str],
    mimic: dict[str, tuple[str, float, float]] | None = None,
) -> tuple[list[int], np.ndarray]:
    """The joint ids to lock and the configuration they are locked at (the spec's fixed
    values, which must lie inside the limits; 0 by default, clipped to the limits; a mimic
    joint without a fixed value follows its source: multiplier × value + offset)."""
    q_ref = pin.neutral(full)
    fixed_values: dict[str, float] = {}
    for robot in spec.robots:
        for jname, value in robot.fixed.items():
            pj = prefixed(robot.name, jname)
            if not full.existJointName(pj):
                raise SceneError(
                    f"scene '{spec.name}': fixed joint '{jname}' not in robot '{robot.name}'"
                )
            if pj in active:
                raise SceneError(f"scene '{spec.name}': joint '{jname}' is active and fixed")
            check_fixed_value(full, pj, value, f"scene '{spec.name}': robot '{robot.name}'")
            fixed_values[pj] = value
    for joint, (source, multiplier, offset) in (mimic or {}).items():
        if joint not in fixed_values and full.existJointName(joint):
            fixed_values[joint] = multiplier * fixed_values.get(source, 0.0) + offset
    lock = []
    for jid in range(1, full.njoints):
        jname = full.names[jid]
        if jname in active:
            continue
        lock.append(jid)
        jm = full.joints[jid]
        if jm.nq == 1:
            lo = full.lowerPositionLimit[jm.idx_q]
            hi = full.upperPositionLimit[jm.idx_q]
            value = fixed_values.get(jname, 0.0)
            q_ref[jm.idx_q] = min(max(value, lo), hi) if lo <= hi else value
    return lock, q_ref


def _joint_arms(spec: SceneSpec, model: pin.Model) -> np.ndarray:
    """(njoints,) the arm index each joint moves with: its own, or its parent's (−1: none)."""
    joint_arm = np.full(model.njoints, -1, dtype=int)
    for a, arm in enumerate(spec.arms):
        for j in arm.joints:
            joint_arm[model.getJointId(prefixed(arm.robot, j))] = a
    for jid in range(1, model.njoints):  # propagate down the tree
        if joint_arm[jid] < 0 and joint_arm[model.parents[jid]] >= 0:
            joint_arm[jid] = joint_arm[model.parents[jid]]
    return joint_arm
