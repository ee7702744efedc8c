"""The key points φ(q): frames along each arm whose origins, expressed in the first arm's base
frame, are the features a boundary model reads; and the task frames the controller moves."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.build import Arm
from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.joints import JointOrder
from multiarm_sca.scene.urdf import SEP, prefixed

#: key points per arm chosen automatically
AUTO_POINTS = 6


@dataclass(frozen=True)
class KeyPoints:
    """Where the key points and task frames are in the model.

    Attributes:
        frame_ids: (m,) Pinocchio frame ids of the key points, arms in scene order.
        arm: (m,) the arm index of each point.
        support: (m, nv) 1 on the velocity indices of the joints that move each point.
        task_frame_ids: (n_arms,) frame ids of the task frames.
        task_support: (n_arms, nv) the same mask for the task frames.
        base_rotation, base_translation: placement of the first arm's base frame in the world
            (the features are expressed in it).
    """

    frame_ids: np.ndarray
    arm: np.ndarray
    support: np.ndarray
    task_frame_ids: np.ndarray
    task_support: np.ndarray
    base_rotation: np.ndarray
    base_translation: np.ndarray

    @property
    def n_points(self) -> int:
        return len(self.frame_ids)

    @property
    def base_identity(self) -> bool:
        """The first arm's base frame is the world frame."""
        return bool(
            np.allclose(self.base_rotation, np.eye(3)) and np.allclose(self.base_translation, 0)
        )


_FRAME_PREFERENCE = ("BODY", "JOINT", "FIXED_JOINT", "OP_FRAME", "SENSOR")


def frame_id(model: pin.Model, name: str) -> int | None:
    """The id of the frame ``name``; when a link and a joint share that name (URDFs may do
    this), the link's. None if there is none."""
    ids = [i for i, f in enumerate(model.frames) if f.name == name]
    if not ids:
        return None
    rank = {t: k for k, t in enumerate(_FRAME_PREFERENCE)}
    return min(ids, key=lambda i: (rank.get(str(model.frames[i].type).split(".")[-1], 9), i))


def existing_frame_id(model: pin.Model, name: str) -> int:
    """:func:`frame_id` of a frame that must exist (a scene's task frame), else
    :class:`SceneError`."""
    fid = frame_id(model, name)
    if fid is None:
        raise SceneError(f"the model has no frame '{name}'")
    return fid


def support_mask(model: pin.Model, joint_id: int) -> np.ndarray:
    """(nv,) 1 on the velocity indices of the joints that move ``joint_id``, else 0."""
    mask = np.zeros(model.nv)
    for s in model.supports[joint_id]:
        if s > 0:
            j = model.joints[s]
            mask[j.idx_v : j.idx_v + j.nv] = 1.0
    return mask


def auto_feature_frames(
    model: pin.Model,
    arm: Arm,
    lower: np.ndarray,
    upper: np.ndarray,
    order: JointOrder,
    n_points: int = AUTO_POINTS,
) -> tuple[str, ...]:
    """Joint origins along the chain plus the task frame: the last ``n_points`` that move
    with the arm, skipping points that coincide with the previous one."""
    names = [prefixed(arm.robot, j) for j in arm.joints] + [arm.task_frame]
    data = model.createData()
    rng = np.random.default_rng(0)
    pos = []
    for _ in range(2):
        q = rng.uniform(lower, upper)
        pin.framesForwardKinematics(model, data, order.to_pinocchio(q))
        pos.append([data.oMf[frame_id(model, n)].translation.copy() for n in names])
    p0, p1 = np.asarray(pos[0]), np.asarray(pos[1])
    keep: list[int] = []
    for k in range(len(names)):
        if np.linalg.norm(p0[k] - p1[k]) < 1e-6:
            continue  # does not move with the arm
        if keep and np.linalg.norm(p0[k] - p0[keep[-1]]) < 1e-3:
            keep[-1] = k  # same point as the previous one: keep the later frame
            continue
        keep.append(k)
    return tuple(names[k] for k in keep[-n_points:])


#: suffix of a key-point frame at the centre of a link's collision geometry (``link3@centre``)
CENTRE = "@centre"


def box_centre(objects: Sequence[pin.GeometryObject]) -> np.ndarray:
    """The centre (3,) [m] of the bounding box of the collision shapes ``objects`` (the
    geometry of one link), in their joint frame."""
    corners = []
    for g in objects:
        shape = g.geometry
        shape.computeLocalAABB()
        lo, hi = np.asarray(shape.aabb_local.min_), np.asarray(shape.aabb_local.max_)
        box = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        corners.append(box @ g.placement.rotation.T + g.placement.translation)
    pts = np.concatenate(corners)
    return 0.5 * (pts.min(axis=0) + pts.max(axis=0))


def add_centre_frames(
    model: pin.Model, geom_model: pin.GeometryModel, names: Sequence[str], scene: str
) -> None:
    """Add a frame for each ``<link>@centre`` name: at the centre of the bounding box of the
    link's collision geometry (in the link's joint frame), so that a key point can sit in the
    middle of a long link rather than at a joint origin that may coincide with the next.

    Raises:
        SceneError: the link does not exist or has no collision geometry.
    """
    for name in names:
        if not name.endswith(CENTRE) or frame_id(model, name) is not None:
            continue
        link = name[: -len(CENTRE)]
        objects = [
            g for g in geom_model.geometryObjects if model.frames[g.parentFrame].name == link
        ]
        if not objects:
            raise SceneError(
                f"scene '{scene}': key point '{name.split(SEP, 1)[-1]}' needs link "
                f"'{link.split(SEP, 1)[-1]}' with collision geometry"
            )
        centre = box_centre(objects)
        joint = objects[0].parentJoint
        parent = objects[0].parentFrame
        model.addFrame(
            pin.Frame(name, joint, parent, pin.SE3(np.eye(3), centre), pin.FrameType.OP_FRAME)
        )


def _frame_id(model: pin.Model, scene: str, arm: Arm, name: str, what: str) -> int:
    fid = frame_id(model, name)
    if fid is None:
        raise SceneError(
            f"scene '{scene}': arm '{arm.name}' has no {what} '{name.split(SEP, 1)[1]}'"
        )
    return fid


def build_key_points(
    model: pin.Model, arms: Sequence[Arm], base_frame: str, scene: str
) -> KeyPoints:
    """Resolve the arms' key-point and task frames and the base frame of the features.

    Raises:
        SceneError: a frame is not in the model.
    """
    fids, owners = [], []
    for a, arm in enumerate(arms):
        for fname in arm.feature_frames:
            fids.append(_frame_id(model, scene, arm, fname, "frame"))
            owners.append(a)
    tids = [_frame_id(model, scene, arm, arm.task_frame, "task frame") for arm in arms]
    base_id = frame_id(model, base_frame)
    if base_id is None:
        raise SceneError(f"scene '{scene}': no base frame '{base_frame}'")
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    base = data.oMf[base_id]

    def mask(ids):
        return np.array([support_mask(model, model.frames[f].parentJoint) for f in ids]).reshape(
            len(ids), model.nv
        )

    return KeyPoints(
        frame_ids=np.asarray(fids, dtype=np.intp),
        arm=np.asarray(owners, dtype=np.intp),
        support=mask(fids),
        task_frame_ids=np.asarray(tids, dtype=np.intp),
        task_support=mask(tids),
        base_rotation=base.rotation.copy(),
        base_translation=base.translation.copy(),
    )
