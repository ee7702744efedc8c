"""The :class:`Scene`: several arms in one Pinocchio model, their collision pairs, the key-point
features φ(q) and their Jacobian, and a fingerprint that identifies the scene exactly."""

from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.distances import inter_arm_pairs
from multiarm_sca.scene.errors import JointVectorError, SceneError
from multiarm_sca.scene.fixed import check_fixed_value
from multiarm_sca.scene.spec import SceneSpec
from multiarm_sca.scene.urdf import SEP, merge_urdfs, prefixed, srdf_disabled_pairs

#: tolerance [rad or m] when checking joint vectors against the position limits
LIMIT_TOL = 1e-9

FINGERPRINT_VERSION = 1


@dataclass(frozen=True)
class Arm:
    """One arm of a scene.

    Attributes:
        name: arm name (``left``).
        robot: the robot (URDF) it belongs to.
        joints: its active joint names, unprefixed, in scene order.
        index: slice of the scene joint vector that holds its joints.
        task_frame: prefixed name of the frame the controller moves.
        feature_frames: prefixed names of its key-point frames.
    """

    name: str
    robot: str
    joints: tuple[str, ...]
    index: slice
    task_frame: str
    feature_frames: tuple[str, ...]


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class Scene:
    """Arms of one or more URDFs in the world (see :func:`multiarm_sca.scene.load_scene`).

    Attributes:
        name: scene name.
        arms: the arms, in scene order.
        n_active: number of active joints (length of q).
        joint_names: ``arm/joint`` names of q, in order.
        lower, upper: position limits of q [rad or m].
        velocity_limit: velocity limits of q [rad/s or m/s].
        model, geom_model: the reduced Pinocchio model (inactive joints locked) and its
            collision geometry.
        collision_pairs: pairs ``(i, j)`` of geometry indices that are checked.
        arm_pairs: pairs ``(a, b)`` of arm indices, ``a < b``.
        pair_collision_indices: for each arm pair, indices into ``collision_pairs``.
        fingerprint: hex SHA-256 over URDF and mesh contents, placements, active joints,
            fixed values, pairs and geometry options.
    """

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        self.name = spec.name
        self.geometry = spec.geometry
        xml, meshes, roots = merge_urdfs(spec)
        self._xml = xml
        try:
            full = pin.buildModelFromXML(xml)
            geom_full = pin.buildGeomFromUrdfString(full, xml, pin.GeometryType.COLLISION)
        except (RuntimeError, ValueError) as exc:
            raise SceneError(f"Pinocchio cannot build scene '{spec.name}': {exc}") from None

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
            raise SceneError(f"scene '{spec.name}': a joint is listed in two arms")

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
        self.fixed_values = {
            full.names[j]: float(q_ref[full.joints[j].idx_q])
            for j in lock
            if full.joints[j].nq == 1
        }
        self.model, self.geom_model = pin.buildReducedModel(full, geom_full, lock, q_ref)
        model = self.model

        # scene order <-> pinocchio order
        self.n_active = len(active)
        self.joint_names: list[str] = []
        perm = []
        arms: list[Arm] = []
        start = 0
        for arm in spec.arms:
            for j in arm.joints:
                jid = model.getJointId(prefixed(arm.robot, j))
                perm.append(model.joints[jid].idx_q)
                self.joint_names.append(f"{arm.name}{SEP}{j}")
            frames = arm.feature_frames or ()
            arms.append(
                Arm(
                    name=arm.name,
                    robot=arm.robot,
                    joints=arm.joints,
                    index=slice(start, start + len(arm.joints)),
                    task_frame=prefixed(arm.robot, arm.task_frame),
                    feature_frames=tuple(prefixed(arm.robot, f) for f in frames),
                )
            )
            start += len(arm.joints)
        assert model.nq == self.n_active == model.nv
        self._perm = np.asarray(perm, dtype=np.intp)  # scene k -> pinocchio idx perm[k]
        self._to_pin = np.argsort(self._perm)  # q_pin = q[_to_pin]
        self._identity = bool(np.all(self._perm == np.arange(self.n_active)))
        self.lower = model.lowerPositionLimit[self._perm].copy()
        self.upper = model.upperPositionLimit[self._perm].copy()
        self.velocity_limit = model.velocityLimit[self._perm].copy()
        if np.any(self.lower > self.upper) or not (
            np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))
        ):
            raise SceneError(f"scene '{spec.name}': active joints need finite position limits")

        # which arm each joint moves
        joint_arm = np.full(model.njoints, -1, dtype=int)
        for a, arm in enumerate(spec.arms):
            for j in arm.joints:
                joint_arm[model.getJointId(prefixed(arm.robot, j))] = a
        for jid in range(1, model.njoints):  # propagate down the tree
            if joint_arm[jid] < 0 and joint_arm[model.parents[jid]] >= 0:
                joint_arm[jid] = joint_arm[model.parents[jid]]
        arms_of_robot: dict[str, list[int]] = {}
        for a, arm in enumerate(spec.arms):
            arms_of_robot.setdefault(arm.robot, []).append(a)

        if self.geometry.mode == "convex":
            self._make_convex()
        # owner arm of each geometry (-1: body shared by several arms)
        owner = []
        link_of_geom = []
        for g in self.geom_model.geometryObjects:
            robot_name = g.name.split(SEP, 1)[0]
            a = joint_arm[g.parentJoint]
            if a < 0:
                candidates = arms_of_robot.get(robot_name, [])
                a = candidates[0] if len(candidates) == 1 else -1
            owner.append(int(a))
            link_of_geom.append(model.frames[g.parentFrame].name)
        self.geometry_owner = np.asarray(owner)

        disabled: set[frozenset[str]] = set()
        if self.geometry.intra_arm:
            for robot in spec.robots:
                if robot.srdf is not None:
                    disabled |= srdf_disabled_pairs(robot.srdf, robot.name)
        pairs: list[tuple[int, int]] = []
        ngeom = len(owner)
        for gi in range(ngeom):
            for gj in range(gi + 1, ngeom):
                oi, oj = owner[gi], owner[gj]
                if oi >= 0 and oj >= 0 and oi != oj:
                    pairs.append((gi, gj))
                elif self.geometry.intra_arm and (oi >= 0 or oj >= 0):
                    obj_i = self.geom_model.geometryObjects[gi]
                    obj_j = self.geom_model.geometryObjects[gj]
                    if obj_i.parentJoint == obj_j.parentJoint:
                        continue
                    if frozenset((link_of_geom[gi], link_of_geom[gj])) in disabled:
                        continue
                    pairs.append((gi, gj))
        if not pairs:
            raise SceneError(f"scene '{spec.name}': no collision pairs between arms")
        self.collision_pairs = pairs
        for gi, gj in pairs:
            self.geom_model.addCollisionPair(pin.CollisionPair(gi, gj))
        n_arms = len(arms)
        self.arm_pairs = [(a, b) for a in range(n_arms) for b in range(a + 1, n_arms)]
        self.pair_collision_indices: dict[tuple[int, int], np.ndarray] = {}
        for a, b in self.arm_pairs:
            idx = [k for k, (gi, gj) in enumerate(pairs) if {owner[gi], owner[gj]} == {a, b}]
            self.pair_collision_indices[(a, b)] = np.asarray(idx, dtype=np.intp)

        # key points
        for arm_i, arm_obj in enumerate(arms):
            if not arm_obj.feature_frames:
                arms[arm_i] = Arm(
                    **{
                        **arm_obj.__dict__,
                        "feature_frames": self._auto_feature_frames(arm_obj),
                    }
                )
        self.arms = arms
        self._roots = roots
        self._meshes = meshes
        self._setup_points()
        self.fingerprint = self._compute_fingerprint()

    def __reduce__(self):
        # Pinocchio data and the cached evaluator hold views that do not survive pickling:
        # a scene travels (e.g. to joblib workers) as its spec and is rebuilt there.
        return (Scene, (self.spec,))

    # ------------------------------------------------------------------ geometry
    def _make_convex(self) -> None:
        for g in self.geom_model.geometryObjects:
            geo = g.geometry
            if hasattr(geo, "buildConvexHull"):
                geo.buildConvexHull(True, "Qt")
                g.geometry = geo.convex

    # ------------------------------------------------------------------ features
    def _auto_feature_frames(self, arm: Arm, n_points: int = 6) -> tuple[str, ...]:
        """Joint origins along the chain plus the task frame: the last ``n_points`` that move."""
        model = self.model
        names = [prefixed(arm.robot, j) for j in arm.joints] + [arm.task_frame]
        data = model.createData()
        rng = np.random.default_rng(0)
        pos = []
        for _ in range(2):
            q = rng.uniform(self.lower, self.upper)
            pin.framesForwardKinematics(model, data, q[self._to_pin])
            pos.append([data.oMf[model.getFrameId(n)].translation.copy() for n in names])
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

    def _setup_points(self) -> None:
        model = self.model
        fids, parents, offsets, owners = [], [], [], []
        for a, arm in enumerate(self.arms):
            for fname in [*arm.feature_frames]:
                if not model.existFrame(fname):
                    raise SceneError(
                        f"scene '{self.name}': arm '{arm.name}' has no frame "
                        f"'{fname.split(SEP, 1)[1]}'"
                    )
                fid = model.getFrameId(fname)
                fids.append(fid)
                parents.append(model.frames[fid].parentJoint)
                offsets.append(model.frames[fid].placement.translation.copy())
                owners.append(a)
        self._point_frames = np.asarray(fids, dtype=np.intp)
        self._point_parents = np.asarray(parents, dtype=np.intp)
        self._point_offsets = np.asarray(offsets)
        self.point_arm = np.asarray(owners, dtype=np.intp)
        self.n_points = len(fids)
        self.n_features = 3 * self.n_points
        mask = np.zeros((self.n_points, model.nv))
        for k, jid in enumerate(parents):
            mask[k] = _support_mask(model, jid)
        self._point_mask = mask
        self._task_frames = []
        for arm in self.arms:
            if not model.existFrame(arm.task_frame):
                raise SceneError(
                    f"scene '{self.name}': arm '{arm.name}' has no task frame "
                    f"'{arm.task_frame.split(SEP, 1)[1]}'"
                )
            self._task_frames.append(model.getFrameId(arm.task_frame))
        # base frame of the first arm: the features are expressed in it
        first = self.spec.arms[0]
        base_name = (
            prefixed(first.robot, first.base_frame)
            if first.base_frame
            else self._roots[first.robot]
        )
        if not model.existFrame(base_name):
            raise SceneError(f"scene '{self.name}': no base frame '{base_name}'")
        data = model.createData()
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        base = data.oMf[model.getFrameId(base_name)]
        self.base_rotation = base.rotation.copy()
        self.base_translation = base.translation.copy()
        self._base_identity = bool(
            np.allclose(self.base_rotation, np.eye(3)) and np.allclose(self.base_translation, 0)
        )

    def feature_columns(self, arms) -> np.ndarray:
        """Indices of the feature columns of the given arms (names or indices), in scene order."""
        idx = sorted(self.arm_index(a) for a in arms)
        pts = np.flatnonzero(np.isin(self.point_arm, idx))
        return (3 * pts[:, None] + np.arange(3)[None, :]).ravel()

    def distance_pairs(self, arms) -> np.ndarray:
        """(k, 2) point-index pairs into the points of ``feature_columns(arms)`` of two arms:
        every key point of the first arm with every key point of the second (see
        :mod:`multiarm_sca.scene.distances`)."""
        idx = sorted(self.arm_index(a) for a in arms)
        if len(idx) != 2 or idx[0] == idx[1]:
            raise SceneError(f"distance pairs need two different arms, got {list(arms)}")
        n_a, n_b = (int(np.count_nonzero(self.point_arm == a)) for a in idx)
        return inter_arm_pairs(n_a, n_b)

    def arm_index(self, arm) -> int:
        if isinstance(arm, int | np.integer):
            if not 0 <= int(arm) < len(self.arms):
                raise SceneError(f"scene '{self.name}' has no arm {arm}")
            return int(arm)
        for i, a in enumerate(self.arms):
            if a.name == arm:
                return i
        raise SceneError(
            f"scene '{self.name}' has no arm '{arm}' (arms: {', '.join(a.name for a in self.arms)})"
        )

    def kinematics(self) -> Kinematics:
        """A fresh evaluator of φ, its Jacobian and the task frames (owns its Pinocchio data)."""
        return Kinematics(self)

    @property
    def _kin(self) -> Kinematics:
        """This thread's evaluator (Pinocchio data are not shareable between threads)."""
        local = self.__dict__.setdefault("_local", threading.local())
        kin = getattr(local, "kin", None)
        if kin is None:
            kin = local.kin = Kinematics(self)
        return kin

    def features(self, Q: np.ndarray, check: bool = True, dtype=np.float64) -> np.ndarray:
        """Key-point features φ(q) of a batch (thread-safe).

        Args:
            Q: (N, n_active) or (n_active,) joint vectors in scene order [rad or m].
            check: validate shape, finiteness and limits first.
            dtype: dtype of the result (e.g. float32 for datasets).

        Returns:
            (N, n_features) (or (n_features,)) positions [m] of the key points, stacked
            ``[x, y, z]`` per point, arms in scene order, expressed in the first arm's base frame.
        """
        Q = np.asarray(Q, dtype=float)
        single = Q.ndim == 1
        Q2 = Q[None] if single else Q
        if check:
            self.check_batch(Q2)
        out = np.empty((Q2.shape[0], self.n_features), dtype=dtype)
        kin = self._kin
        for n in range(Q2.shape[0]):
            kin.positions(Q2[n], out=out[n])
        return out[0] if single else out

    def feature_jacobian(self, q: np.ndarray) -> np.ndarray:
        """∂φ/∂q at q: (n_features, n_active), columns in scene order."""
        q = self.check_q(q)
        _, jac = self._kin.features_and_jacobian(q)
        return jac.copy()

    # ------------------------------------------------------------------ checks
    def check_q(self, q, what: str = "q") -> np.ndarray:
        """Return q as a float array of shape (n_active,), or raise :class:`JointVectorError`."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_active,):
            raise JointVectorError(
                f"{what} has shape {arr.shape}; scene '{self.name}' needs ({self.n_active},)", q
            )
        self._check_values(arr[None], what)
        return arr

    def check_batch(self, Q, what: str = "Q") -> np.ndarray:
        arr = np.asarray(Q, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != self.n_active:
            raise JointVectorError(
                f"{what} has shape {arr.shape}; scene '{self.name}' needs (N, {self.n_active})", Q
            )
        self._check_values(arr, what)
        return arr

    def _check_values(self, arr: np.ndarray, what: str) -> None:
        bad = ~np.isfinite(arr)
        if bad.any():
            n, k = np.argwhere(bad)[0]
            raise JointVectorError(
                f"{what} is not finite: {self.joint_names[k]} = {arr[n, k]}"
                + (f" (row {n})" if arr.shape[0] > 1 else ""),
                arr,
            )
        out = (arr < self.lower - LIMIT_TOL) | (arr > self.upper + LIMIT_TOL)
        if out.any():
            n, k = np.argwhere(out)[0]
            raise JointVectorError(
                f"{what} outside the joint limits: {self.joint_names[k]} = {arr[n, k]:.6g} not in "
                f"[{self.lower[k]:.6g}, {self.upper[k]:.6g}]"
                + (f" (row {n})" if arr.shape[0] > 1 else ""),
                arr,
            )

    def to_pinocchio(self, Q: np.ndarray) -> np.ndarray:
        """Reorder scene-order joint vectors (..., n_active) to Pinocchio's order."""
        return Q if self._identity else Q[..., self._to_pin]

    def from_pinocchio(self, Q: np.ndarray) -> np.ndarray:
        return Q if self._identity else Q[..., self._perm]

    @cached_property
    def home(self) -> np.ndarray:
        """A configuration inside the limits: the middle of each joint range."""
        return 0.5 * (self.lower + self.upper)

    # ------------------------------------------------------------------ identity
    def _compute_fingerprint(self) -> str:
        robots = []
        for r in self.spec.robots:
            robots.append(
                {
                    "name": r.name,
                    "urdf": _sha256_file(r.urdf),
                    "meshes": sorted(_sha256_file(p) for p in self._meshes[r.name]),
                    "xyz": [round(v, 12) for v in r.xyz],
                    "rpy": [round(v, 12) for v in r.rpy],
                }
            )
        gm = self.geom_model.geometryObjects
        doc = {
            "version": FINGERPRINT_VERSION,
            "robots": robots,
            "arms": [
                {"name": a.name, "robot": a.robot, "joints": list(a.joints)} for a in self.arms
            ],
            "fixed": {k: round(v, 12) for k, v in sorted(self.fixed_values.items())},
            "pairs": [[gm[i].name, gm[j].name] for i, j in self.collision_pairs],
            "geometry": {
                "mode": self.geometry.mode,
                "inflation": self.geometry.inflation,
                "intra_arm": self.geometry.intra_arm,
            },
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()

    def feature_spec(self) -> dict:
        """What φ is: the key-point frames per arm and the base frame (stored in model files)."""
        return {
            "arms": [a.name for a in self.arms],
            "frames": [list(a.feature_frames) for a in self.arms],
            "n_features": self.n_features,
        }

    def describe(self) -> str:
        lines = [f"scene       {self.name}", f"fingerprint {self.fingerprint}"]
        lines.append(
            f"arms        {len(self.arms)}   active joints {self.n_active}   "
            f"features {self.n_features} ({self.n_points} key points)"
        )
        lines.append(
            f"geometry    {len(self.geom_model.geometryObjects)} objects, "
            f"mode {self.geometry.mode}, "
            f"inflation {self.geometry.inflation} m, {len(self.collision_pairs)} collision pairs"
        )
        for a, b in self.arm_pairs:
            lines.append(
                f"  pair {self.arms[a].name}-{self.arms[b].name}: "
                f"{len(self.pair_collision_indices[(a, b)])} geometry pairs"
            )
        for arm in self.arms:
            robot = next(r for r in self.spec.robots if r.name == arm.robot)
            lines.append(
                f"arm {arm.name}  (robot {arm.robot}: {robot.urdf.name}, xyz {list(robot.xyz)}, "
                f"rpy {list(robot.rpy)})"
            )
            lines.append(f"  task frame {arm.task_frame.split(SEP, 1)[1]}")
            lines.append(
                "  key points " + ", ".join(f.split(SEP, 1)[1] for f in arm.feature_frames)
            )
            for k in range(arm.index.start, arm.index.stop):
                lines.append(
                    f"  {self.joint_names[k]:<28} [{self.lower[k]:+.4f}, {self.upper[k]:+.4f}]"
                    f"  vmax {self.velocity_limit[k]:.3f}"
                )
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"Scene({self.name!r}, arms={[a.name for a in self.arms]}, n_active={self.n_active}, "
            f"fingerprint={self.fingerprint[:12]})"
        )


class Kinematics:
    """Forward kinematics of a scene with preallocated buffers: φ(q), ∂φ/∂q, task frames.

    The same code computes features for training (:meth:`Scene.features`) and at run time.
    Jacobians are derived from Pinocchio's joint Jacobians (``computeJointJacobians``, world
    frame): for a point p attached to the chain, ``J_p = J_v − [p]× J_ω`` over its supporting
    joints. The key points and the task-frame origins are computed together in one pass, and
    their positions are read from Pinocchio's frame placements through one strided view (see
    :func:`frame_translations`). Not thread-safe: create one per thread with
    :meth:`Scene.kinematics`.
    """

    def __reduce__(self):
        return (Kinematics, (self.scene,))

    def __init__(self, scene: Scene):
        self.scene = scene
        self.model = model = scene.model
        self.data = data = model.createData()
        n, n_arms = scene.n_points, len(scene.arms)
        self._n = n
        # key points first, then the task-frame origins
        self._fids = np.concatenate(
            [scene._point_frames, np.asarray(scene._task_frames, dtype=np.intp)]
        )
        task_mask = np.zeros((n_arms, model.nv))
        for a, fid in enumerate(scene._task_frames):
            task_mask[a] = _support_mask(model, model.frames[fid].parentJoint)
        self._task_angular_mask = task_mask
        mask = np.vstack([scene._point_mask, task_mask])  # (n + n_arms, nv)
        self._mask = np.repeat(mask, 3, axis=0)  # (3(n + n_arms), nv)
        self._oMf = data.oMf
        self._translations = frame_translations(model, data)
        # linear and angular rows of Pinocchio's joint Jacobians (views, checked once)
        self._J_views = joint_jacobian_views(model, data)
        m = n + n_arms
        self._P = np.empty((m, 3))
        # −[p]× = Σ_c p_c G_c with G_c = −[e_c]× = ε_{c··} (Levi-Civita): the (m, 9) product
        # P @ G reshaped to (3m, 3) stacks −[p_k]×
        G = np.zeros((3, 3, 3))
        for c, i, j in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            G[c, i, j], G[c, j, i] = 1.0, -1.0
        self._G = G.reshape(3, 9)
        self._Px = np.empty((m, 9))
        self._Px3 = self._Px.reshape(-1, 3)  # rows of −[p_k]×
        self._Jp = np.empty((m, 3, model.nv))
        self._Jp_flat = self._Jp.reshape(-1, model.nv)
        self._Jp_task = self._Jp_flat[3 * n :]  # linear rows of the task frames
        self._P_task = self._P[n:]  # the task-frame origins
        self._T = np.empty((n_arms, 3))
        self._TJ = np.empty((n_arms, 6, scene.n_active))
        # in the common case (scene order = Pinocchio order, first base at the origin) φ and
        # ∂φ/∂q are views of the point buffers: no copies
        self._views = scene._identity and scene._base_identity
        if self._views:
            self.phi = self._P[:n].reshape(-1)
            self.jac = self._Jp_flat[: scene.n_features]
        else:
            self.phi = np.empty(scene.n_features)
            self.jac = np.empty((scene.n_features, scene.n_active))

    def _fill_points(self) -> np.ndarray:
        """Positions (world) of the key points and task-frame origins after an FK pass."""
        P = self._P
        if self._translations is not None:
            self._translations.take(self._fids, axis=0, out=P)
        else:  # the placements are not one strided block: read them one by one
            oMf = self._oMf
            for k, f in enumerate(self._fids.tolist()):
                P[k] = oMf[f].translation
        return P

    def positions(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """φ(q) without Jacobian (q in scene order, unchecked), into ``out`` if given."""
        pin.framesForwardKinematics(self.model, self.data, self.scene.to_pinocchio(q))
        phi = self._express(self._fill_points()[: self._n]).ravel()
        if out is None:
            return phi.copy()
        out[:] = phi
        return out

    def _express(self, P: np.ndarray) -> np.ndarray:
        sc = self.scene
        if sc._base_identity:
            return P
        return (P - sc.base_translation) @ sc.base_rotation

    def features_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(φ(q) (n_features,), ∂φ/∂q (n_features, n_active)); buffers are reused per call."""
        sc = self.scene
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q if sc._identity else sc.to_pinocchio(q))
        pin.updateFramePlacements(model, data)
        P = self._fill_points()
        # J_p = J_v − [p]× J_ω for every point: (3m, 3) @ (3, nv), then J_v and the supports
        Jv, Jw = self._J_views or (data.J[:3], data.J[3:])
        np.dot(P, self._G, out=self._Px)
        flat = self._Jp_flat
        np.dot(self._Px3, Jw, out=flat)
        self._Jp += Jv
        flat *= self._mask
        if self._views:
            return self.phi, self.jac
        nf = sc.n_features
        jac = flat[:nf]
        if not sc._base_identity:
            R = sc.base_rotation
            jac = (R.T @ jac.reshape(sc.n_points, 3, -1)).reshape(nf, -1)
        if sc._identity:
            self.jac[:] = jac
        else:
            self.jac[:] = jac[:, sc._perm]
        self.phi[:] = self._express(P[: self._n]).ravel()
        return self.phi, self.jac

    def task(self, twist: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Task frames after :meth:`features_and_jacobian` (same q): positions (n_arms, 3)
        [m, world] and Jacobians (n_arms, 3 or 6, n_active): rows 0–2 map q̇ to the linear
        velocity of the frame origin [m/s], rows 3–5 (with ``twist``) to the angular velocity
        [rad/s], world axes (Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame Jacobian). Buffers are
        reused."""
        sc = self.scene
        T, TJ = self._T, self._TJ
        T[:] = self._P_task
        lin = self._Jp[self._n :]
        if sc._identity:
            TJ[:, :3] = lin
        else:
            TJ[:, :3] = lin[:, :, sc._perm]
        if twist:
            ang = self.data.J[3:][None] * self._task_angular_mask[:, None, :]
            TJ[:, 3:] = ang if sc._identity else ang[:, :, sc._perm]
        return T, TJ if twist else TJ[:, :3]

    def task_positions(self) -> np.ndarray:
        """Task-frame origins (n_arms, 3) [m, world] after any FK pass (:meth:`positions` or
        :meth:`features_and_jacobian`; a copy)."""
        return self._P_task.copy()

    def task_jacobian_into(self, out: np.ndarray, twist: bool = False) -> None:
        """Write the stacked task Jacobians (n_arms·(3 or 6), n_active), arm by arm as
        :meth:`task`, into ``out`` after :meth:`features_and_jacobian` (one copy in the common
        case)."""
        sc = self.scene
        if twist or not sc._identity:
            _, TJ = self.task(twist)
            out[...] = TJ.reshape(out.shape)
            return
        out[...] = self._Jp_task


def _support_mask(model, joint_id: int) -> np.ndarray:
    """(nv,) 1 on the velocity indices of the joints that move ``joint_id``, else 0."""
    mask = np.zeros(model.nv)
    for s in model.supports[joint_id]:
        if s > 0:
            j = model.joints[s]
            mask[j.idx_v : j.idx_v + j.nv] = 1.0
    return mask


def _probe_configuration(model) -> np.ndarray:
    """A valid configuration for the one-off checks below: mid-limits (0 where unbounded)."""
    q = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
    return np.where(np.isfinite(q), q, 0.0)


def joint_jacobian_views(model, data) -> tuple[np.ndarray, np.ndarray] | None:
    """The linear (3, nv) and angular (3, nv) rows of ``data.J`` as views that follow every
    ``computeJointJacobians`` (Pinocchio keeps them in place: checked here after one pass),
    or None if ``data.J`` is not such a view (then it is read after each pass)."""
    J = data.J
    pin.computeJointJacobians(model, data, _probe_configuration(model))
    if not (np.shares_memory(J, data.J) and np.array_equal(J, data.J)):
        return None
    return J[:3], J[3:]


def frame_translations(model, data) -> np.ndarray | None:
    """A read-only (n_frames, 3) view of the translations of ``data.oMf``, or None.

    Pinocchio keeps the frame placements in one contiguous vector and exposes each
    translation as a view into it; when the views are evenly strided (checked here for every
    frame, and their values against the one-by-one reads after a forward-kinematics pass),
    one strided view reads all of them at once instead of one Python call per frame. The view
    is valid while ``data`` lives (Pinocchio never reallocates the vector of a Data object).
    """
    oMf = data.oMf
    nf = model.nframes
    views = [oMf[i].translation for i in range(nf)]
    addr = np.array([v.__array_interface__["data"][0] for v in views], dtype=np.int64)
    first = views[0]
    if first.strides != (8,) or first.dtype != np.float64:
        return None
    stride = int(addr[1] - addr[0]) if nf > 1 else 24
    if stride < 24 or stride % 8 or np.any(addr != addr[0] + stride * np.arange(nf)):
        return None
    view = np.lib.stride_tricks.as_strided(
        first, shape=(nf, 3), strides=(stride, 8), writeable=False
    )
    pin.framesForwardKinematics(model, data, _probe_configuration(model))
    if not np.array_equal(view, np.array([oMf[i].translation for i in range(nf)])):
        return None
    return view
