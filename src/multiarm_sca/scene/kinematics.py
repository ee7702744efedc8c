"""Forward kinematics of a scene with preallocated buffers: φ(q), ∂φ/∂q and the task frames.

One :meth:`Kinematics.update` per configuration, then getters that read its results (as pink's
``Configuration.update``): the same code computes features for training and at run time.
Jacobians are derived from Pinocchio's joint Jacobians (``computeJointJacobians``, world frame):
for a point p attached to the chain, ``J_p = J_v − [p]× J_ω`` over its supporting joints. The
key points and the task-frame origins are computed together in one pass, and their positions
are read from Pinocchio's frame placements through one strided view (see
:func:`frame_translations`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.errors import SceneError

if TYPE_CHECKING:
    from multiarm_sca.scene.build import Arm
    from multiarm_sca.scene.joints import JointOrder
    from multiarm_sca.scene.keypoints import KeyPoints

_NONE, _POSITIONS, _JACOBIANS = 0, 1, 2


class KinematicScene(Protocol):
    """What :class:`Kinematics` reads of a scene: a :class:`~multiarm_sca.scene.Scene` (named
    by this interface, so that this module does not import the scene module that imports it)."""

    @property
    def model(self) -> pin.Model: ...

    @property
    def arms(self) -> Sequence[Arm]: ...

    @property
    def order(self) -> JointOrder: ...

    @property
    def n_active(self) -> int: ...

    @property
    def key_points(self) -> KeyPoints: ...


class Kinematics:
    """φ(q), ∂φ/∂q and the task frames of one scene (owns its Pinocchio data; not
    thread-safe: make one per thread with :meth:`Scene.kinematics`).

    Usage::

        kin.update(q, jacobians=True)          # q: scene order [rad or m], unchecked
        kin.features(), kin.feature_jacobian(), kin.task_positions(), kin.task_jacobians()

    The getters return buffers that the next :meth:`update` overwrites (copy to keep them).
    """

    def __reduce__(self):
        return (Kinematics, (self.scene,))

    def __init__(self, scene: KinematicScene):
        self.scene = scene
        self.model = model = scene.model
        self.data = data = model.createData()
        kp = scene.key_points
        n, n_arms = kp.n_points, len(scene.arms)
        self._n = n
        self._order = scene.order
        self._to_pin = scene.order.to_pinocchio
        self._identity = scene.order.identity
        self._base_identity = kp.base_identity
        self._R, self._t = kp.base_rotation, kp.base_translation
        self._fids = np.concatenate([kp.frame_ids, kp.task_frame_ids])  # points, then tasks
        self._task_angular_mask = kp.task_support
        self._mask = np.repeat(np.vstack([kp.support, kp.task_support]), 3, axis=0)
        self._oMf = data.oMf
        self._translations = frame_translations(model, data)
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
        self._TJ = np.empty((n_arms, 6, scene.n_active))
        # in the common case (scene order = Pinocchio order, first base at the origin) φ and
        # ∂φ/∂q are views of the point buffers: no copies
        self._views = self._identity and self._base_identity
        if self._views:
            self._phi = self._P[:n].reshape(-1)
            self._jac = self._Jp_flat[: 3 * n]
        else:
            self._phi = np.empty(3 * n)
            self._jac = np.empty((3 * n, scene.n_active))
        self._state = _NONE

    # ------------------------------------------------------------------ update
    def update(self, q: np.ndarray, jacobians: bool = False) -> None:
        """Forward kinematics at q (n_active,) in scene order [rad or m] (not checked: see
        ``scene.limits.check``); with ``jacobians`` also ∂φ/∂q and the task Jacobians."""
        model, data = self.model, self.data
        q_pin = q if self._identity else self._to_pin(q)
        if not jacobians:
            pin.framesForwardKinematics(model, data, q_pin)
            self._fill_points()
            if not self._views:
                self._phi[:] = self._express(self._P[: self._n]).ravel()
            self._state = _POSITIONS
            return
        pin.computeJointJacobians(model, data, q_pin)
        pin.updateFramePlacements(model, data)
        P = self._fill_points()
        # J_p = J_v − [p]× J_ω for every point: (3m, 3) @ (3, nv), then J_v and the supports
        Jv, Jw = self._J_views or (data.J[:3], data.J[3:])
        np.dot(P, self._G, out=self._Px)
        flat = self._Jp_flat
        np.dot(self._Px3, Jw, out=flat)
        self._Jp += Jv
        flat *= self._mask
        self._state = _JACOBIANS
        if self._views:
            return
        nf = 3 * self._n
        jac = flat[:nf]
        if not self._base_identity:
            jac = (self._R.T @ jac.reshape(self._n, 3, -1)).reshape(nf, -1)
        self._jac[:] = jac if self._identity else jac[:, self._order.perm]
        self._phi[:] = self._express(P[: self._n]).ravel()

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

    def _express(self, P: np.ndarray) -> np.ndarray:
        if self._base_identity:
            return P
        return (P - self._t) @ self._R

    def _need(self, state: int, what: str) -> None:
        if self._state < state:
            call = "update(q, jacobians=True)" if state == _JACOBIANS else "update(q)"
            raise SceneError(f"Kinematics.{what} needs {call} first")

    # ------------------------------------------------------------------ getters
    def features(self) -> np.ndarray:
        """φ (n_features,) [m]: key points stacked ``[x, y, z]``, in the first arm's base
        frame."""
        self._need(_POSITIONS, "features()")
        return self._phi

    def feature_jacobian(self) -> np.ndarray:
        """∂φ/∂q (n_features, n_active), columns in scene order."""
        self._need(_JACOBIANS, "feature_jacobian()")
        return self._jac

    def task_positions(self) -> np.ndarray:
        """Task-frame origins (n_arms, 3) [m, world] (a copy)."""
        self._need(_POSITIONS, "task_positions()")
        return self._P_task.copy()

    def task_jacobians(self, twist: bool = False) -> np.ndarray:
        """Task-frame Jacobians (n_arms, 3 or 6, n_active): rows 0–2 map q̇ to the linear
        velocity of the frame origin [m/s], rows 3–5 (with ``twist``) to the angular velocity
        [rad/s], world axes (Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame Jacobian)."""
        self._need(_JACOBIANS, "task_jacobians()")
        TJ = self._TJ
        lin = self._Jp[self._n :]
        TJ[:, :3] = lin if self._identity else lin[:, :, self._order.perm]
        if not twist:
            return TJ[:, :3]
        ang = self.data.J[3:][None] * self._task_angular_mask[:, None, :]
        TJ[:, 3:] = ang if self._identity else ang[:, :, self._order.perm]
        return TJ

    def task_jacobian_into(self, out: np.ndarray, twist: bool = False) -> None:
        """Write the stacked task Jacobians (n_arms·(3 or 6), n_active), arm by arm, into
        ``out`` (one copy in the common case)."""
        if twist or not self._identity:
            out[...] = self.task_jacobians(twist).reshape(out.shape)
            return
        self._need(_JACOBIANS, "task_jacobian_into()")
        out[...] = self._Jp_task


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
