"""The :class:`Scene`: several arms in one Pinocchio model, their collision pairs, the key-point
features φ(q) and their Jacobian, and a fingerprint that identifies the scene exactly.

Each part is built in its own module: :mod:`.build` (model, arms, joint order),
:mod:`.pairs` (checked geometry pairs), :mod:`.keypoints` (φ's frames), :mod:`.kinematics`
(φ, ∂φ/∂q and task frames from q), :mod:`.joints` (the validation rule of q) and
:mod:`.fingerprint`.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Sequence
from functools import cached_property

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.build import Arm, build_model
from multiarm_sca.scene.distances import inter_arm_pairs
from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.fingerprint import scene_fingerprint
from multiarm_sca.scene.joints import JointLimits
from multiarm_sca.scene.keypoints import add_centre_frames, auto_feature_frames, build_key_points
from multiarm_sca.scene.kinematics import Kinematics
from multiarm_sca.scene.motion_limits import arm_limits
from multiarm_sca.scene.pairs import checked_pairs, geometry_owners, make_convex, pairs_of_arm_pairs
from multiarm_sca.scene.spec import SceneSpec
from multiarm_sca.scene.urdf import SEP, prefixed

__all__ = ["Arm", "Kinematics", "Scene"]


class Scene:
    """Arms of one or more URDFs in the world (see :func:`multiarm_sca.scene.load_scene`).

    Attributes:
        name: scene name.
        arms: the arms, in scene order.
        n_active: number of active joints (length of q).
        joint_names: ``arm/joint`` names of q, in order.
        lower, upper: position limits of q [rad or m].
        velocity_limit: velocity limits of q [rad/s or m/s].
        acceleration_limit, jerk_limit: acceleration [rad/s²] and jerk [rad/s³] limits of q
            (:mod:`.motion_limits`: the robots' table, the scene file's overrides).
        limits: the :class:`~multiarm_sca.scene.joints.JointLimits` that validate q.
        order: scene order ↔ Pinocchio order.
        model, geom_model: the reduced Pinocchio model (inactive joints locked) and its
            collision geometry.
        collision_pairs: pairs ``(i, j)`` of geometry indices that are checked.
        geometry_owner: the arm of each geometry (−1: shared).
        arm_pairs: pairs ``(a, b)`` of arm indices, ``a < b``.
        pair_collision_indices: for each arm pair, indices into ``collision_pairs``.
        key_points: where φ's points and the task frames are in the model.
        point_arm: the arm of each key point.
        n_points, n_features: number of key points, and 3 × that.
        fingerprint: hex SHA-256 over URDF and mesh contents, placements, active joints,
            fixed values, pairs and geometry options.
    """

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        self.name = spec.name
        self.geometry = spec.geometry
        built = build_model(spec)
        self.model, self.geom_model = built.model, built.geom_model
        self.urdf_xml = built.xml
        self.root_links = built.roots
        self.fixed_values = built.fixed_values
        self.order = built.order
        self.joint_names = built.joint_names
        self.n_active = len(built.joint_names)
        self.lower, self.upper, self.velocity_limit = built.lower, built.upper, built.velocity
        self.limits = JointLimits(
            spec.name, self.joint_names, self.lower, self.upper, self.velocity_limit
        )
        self.acceleration_limit, self.jerk_limit = self._motion_limits(spec, built.arms)
        self._home = self._home_of(spec, built.arms)

        if self.geometry.mode == "convex":
            make_convex(self.geom_model)
        self.geometry_owner = geometry_owners(spec, self.model, self.geom_model, built.joint_arm)
        self.collision_pairs = checked_pairs(spec, self.model, self.geom_model, self.geometry_owner)
        for gi, gj in self.collision_pairs:
            self.geom_model.addCollisionPair(pin.CollisionPair(gi, gj))
        n_arms = len(built.arms)
        self.arm_pairs = [(a, b) for a in range(n_arms) for b in range(a + 1, n_arms)]
        self.pair_collision_indices = pairs_of_arm_pairs(
            self.collision_pairs, self.geometry_owner, n_arms
        )

        add_centre_frames(
            self.model,
            self.geom_model,
            [f for arm in built.arms for f in arm.feature_frames],
            spec.name,
        )
        self.arms = [self._with_key_point_frames(arm) for arm in built.arms]
        first = spec.arms[0]
        base = (
            prefixed(first.robot, first.base_frame)
            if first.base_frame
            else built.roots[first.robot]
        )
        self.key_points = build_key_points(self.model, self.arms, base, spec.name)
        self.point_arm = self.key_points.arm
        self.n_points = self.key_points.n_points
        self.n_features = 3 * self.n_points
        self.fingerprint = scene_fingerprint(
            spec,
            built.meshes,
            self.arms,
            self.fixed_values,
            self.geom_model,
            self.collision_pairs,
            built.urdf_hashes,
        )

    def _motion_limits(self, spec: SceneSpec, arms: Sequence[Arm]) -> tuple[np.ndarray, np.ndarray]:
        """(n_active,) acceleration and jerk limits, arm by arm (:func:`.arm_limits`)."""
        urdf = {r.name: r.urdf for r in spec.robots}
        acc, jerk = np.empty(self.n_active), np.empty(self.n_active)
        for arm, a in zip(arms, spec.arms, strict=True):
            acc[arm.index], jerk[arm.index] = arm_limits(
                urdf[a.robot], a.joints, self.velocity_limit[arm.index], dict(a.acceleration),
                dict(a.jerk), f"scene '{spec.name}': arm '{a.name}'",
            )  # fmt: skip
        return acc, jerk

    def _home_of(self, spec: SceneSpec, arms: Sequence[Arm]) -> np.ndarray:
        """(n_active,) the arms' ``home`` of the scene file, else the middle of their ranges;
        :class:`SceneError` for a value outside its joint's range."""
        home = 0.5 * (self.lower + self.upper)
        for a, arm in zip(spec.arms, arms, strict=True):
            if a.home is None:
                continue
            values = np.asarray(a.home, dtype=float)
            lo, hi = self.lower[arm.index], self.upper[arm.index]
            for j, v, low, high in zip(a.joints, values, lo, hi, strict=True):
                if not low <= v <= high:
                    raise SceneError(
                        f"scene '{spec.name}': arm '{a.name}': home of joint {j!r} is {v:g}, "
                        f"outside its range [{low:g}, {high:g}]"
                    )
            home[arm.index] = values
        return home

    def _with_key_point_frames(self, arm: Arm) -> Arm:
        """The arm with its key-point frames: those of the spec, else chosen automatically."""
        if arm.feature_frames:
            return arm
        frames = auto_feature_frames(self.model, arm, self.lower, self.upper, self.order)
        return dataclasses.replace(arm, feature_frames=frames)

    def __reduce__(self):
        # Pinocchio data and the cached evaluator hold views that do not survive pickling:
        # a scene travels (e.g. to joblib workers) as its spec and is rebuilt there.
        return (Scene, (self.spec,))

    # ------------------------------------------------------------------ arms
    def arm_index(self, arm) -> int:
        """The index of an arm given by index or name, or :class:`SceneError`."""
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

    def arm_pair(self, arms: str | Sequence[int | str]) -> tuple[int, int]:
        """The arm pair ``(a, b)``, a < b, given as ``"left,right"``, two names or two indices
        (``"0,1"`` too); :class:`SceneError` if it is not two different arms of this scene."""
        items: Sequence[int | str]
        if isinstance(arms, str):
            items = [int(p) if p.strip().isdigit() else p.strip() for p in arms.split(",")]
        else:
            items = list(arms)
        if len(items) != 2:
            raise SceneError(f"an arm pair needs two arms, got {list(items)}")
        a, b = sorted(self.arm_index(x) for x in items)
        if a == b:
            raise SceneError(f"an arm pair needs two different arms, got {list(items)}")
        return a, b

    def feature_columns(self, arms) -> np.ndarray:
        """Indices of the feature columns of the given arms (names or indices), in scene order."""
        idx = sorted(self.arm_index(a) for a in arms)
        pts = np.flatnonzero(np.isin(self.point_arm, idx))
        return (3 * pts[:, None] + np.arange(3)[None, :]).ravel()

    def distance_pairs(self, arms) -> np.ndarray:
        """(k, 2) point-index pairs into the points of ``feature_columns(arms)`` of two arms:
        every key point of the first arm with every key point of the second (see
        :mod:`multiarm_sca.scene.distances`)."""
        a, b = self.arm_pair(list(arms))
        n_a, n_b = (int(np.count_nonzero(self.point_arm == i)) for i in (a, b))
        return inter_arm_pairs(n_a, n_b)

    # ------------------------------------------------------------------ features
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
            self.limits.check_batch(Q2)
        out = np.empty((Q2.shape[0], self.n_features), dtype=dtype)
        kin = self._kin
        for n in range(Q2.shape[0]):
            kin.update(Q2[n])
            out[n] = kin.features()
        return out[0] if single else out

    def feature_jacobian(self, q: np.ndarray) -> np.ndarray:
        """∂φ/∂q at q: (n_features, n_active), columns in scene order."""
        q = self.check_q(q)
        kin = self._kin
        kin.update(q, jacobians=True)
        return kin.feature_jacobian().copy()

    # ------------------------------------------------------------------ checks
    def check_q(self, q, what: str = "q") -> np.ndarray:
        """q as a float array (n_active,), or :class:`JointVectorError` (``limits.check``)."""
        return self.limits.check(q, what)

    def check_batch(self, Q, what: str = "Q") -> np.ndarray:
        """Q as a float array (N, n_active), or :class:`JointVectorError`."""
        return self.limits.check_batch(Q, what)

    def to_pinocchio(self, Q: np.ndarray) -> np.ndarray:
        """Reorder scene-order joint vectors (..., n_active) to Pinocchio's order."""
        return self.order.to_pinocchio(Q)

    @cached_property
    def home(self) -> np.ndarray:
        """The home configuration (inside the limits): each arm's ``home`` of the scene file,
        else the middle of its joint ranges."""
        return self._home

    # ------------------------------------------------------------------ identity
    def feature_spec(self) -> dict:
        """What φ is: the key-point frames per arm and the base frame (stored in model files)."""
        return {
            "arms": [a.name for a in self.arms],
            "frames": [list(a.feature_frames) for a in self.arms],
            "n_features": self.n_features,
        }

    def describe(self) -> str:
        """A multi-line human-readable summary (``multiarm-sca scene show``)."""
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
