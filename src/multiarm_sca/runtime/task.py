"""Task-frame Jacobians of every arm from the forward-kinematics pass of the features.

After ``scene.kinematics().features_and_jacobian(q)`` (which runs Pinocchio's
``computeJointJacobians`` and ``updateFramePlacements``), the Jacobian of each task frame is
read with ``getFrameJacobian(..., LOCAL_WORLD_ALIGNED)``: rows 0–2 map q̇ to the linear velocity
of the frame origin [m/s], rows 3–5 to the angular velocity [rad/s], both in world axes — the
same quantity as ``Kinematics.task()``, written straight into a preallocated block.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from multiarm_sca.scene import Kinematics


class TaskJacobians:
    """Fill the stacked task Jacobian (n_arms·rows, n_active), scene order.

    Args:
        kin: the evaluator whose Pinocchio data holds the current FK pass.
        twist: 6 rows per arm (linear, angular) instead of 3 (linear).
        out: array (or view, e.g. a block of the QP's A) to write into; default a new one.
    """

    def __init__(self, kin: Kinematics, twist: bool = False, out: np.ndarray | None = None):
        scene = kin.scene
        self.kin = kin
        self.rows = 6 if twist else 3
        self._frames = [scene.model.getFrameId(a.task_frame) for a in scene.arms]
        self._perm = None if np.array_equal(
            scene.to_pinocchio(np.arange(scene.n_active)), np.arange(scene.n_active)
        ) else scene.from_pinocchio(np.arange(scene.n_active))  # fmt: skip
        shape = (len(self._frames) * self.rows, scene.n_active)
        if out is not None and out.shape != shape:
            raise ValueError(f"out has shape {out.shape}, expected {shape}")
        self.out = np.zeros(shape) if out is None else out

    def __call__(self) -> np.ndarray:
        """The stacked Jacobian for the q of the last FK pass (buffer reused)."""
        model, data, r = self.kin.model, self.kin.data, self.rows
        out = self.out
        for a, fid in enumerate(self._frames):
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            out[a * r : (a + 1) * r] = J[:r] if self._perm is None else J[:r, self._perm]
        return out
