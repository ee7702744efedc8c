"""Task-frame Jacobians of every arm from the forward-kinematics pass of the features.

After ``scene.kinematics().features_and_jacobian(q)`` the task-frame origins have been
computed with the key points (one pass, see :class:`~multiarm_sca.scene.Kinematics`):
rows 0–2 of each arm's block map q̇ to the linear velocity of the frame origin [m/s], rows 3–5
(twists) to the angular velocity [rad/s], both in world axes — Pinocchio's
``LOCAL_WORLD_ALIGNED`` frame Jacobian — written straight into a preallocated block.
"""

from __future__ import annotations

import numpy as np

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
        self.twist = bool(twist)
        self.rows = 6 if twist else 3
        self.n_arms = len(scene.arms)
        shape = (self.n_arms * self.rows, scene.n_active)
        if out is not None and out.shape != shape:
            raise ValueError(f"out has shape {out.shape}, expected {shape}")
        self.out = np.zeros(shape) if out is None else out

    def __call__(self) -> np.ndarray:
        """The stacked Jacobian for the q of the last FK pass (buffer reused)."""
        self.kin.task_jacobian_into(self.out, self.twist)
        return self.out
