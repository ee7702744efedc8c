"""Position-only inverse kinematics of the task frames, used to build scenario start
configurations and to check that targets are reachable.

Damped least squares on all arms at once, with e = x* − x (n_arms × 3) [m]:

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e,      q ← clip(q + Δq, lower, upper),

step length capped to ``max_step`` [rad]; stops when ``max_a ‖e_a‖ < tol``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiarm_sca.scene import Scene


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve_ik`: ``q`` (n_active,), per-arm residual ``error`` [m]."""

    q: np.ndarray
    error: np.ndarray
    iterations: int

    @property
    def converged(self) -> bool:
        return bool(np.all(np.isfinite(self.error)))


def solve_ik(
    scene: Scene,
    q0: np.ndarray,
    targets: np.ndarray,
    tol: float = 1e-3,
    max_iter: int = 200,
    damping: float = 0.05,
    max_step: float = 0.2,
) -> IKResult:
    """Move the task frames of every arm to ``targets`` (n_arms, 3) [m] from ``q0``.

    Returns an :class:`IKResult` whose ``error`` is the residual distance [m] of each arm
    (``inf`` where the tolerance was not reached).
    """
    kin = scene.kinematics()
    q = np.clip(np.asarray(q0, dtype=float).copy(), scene.lower, scene.upper)
    n_arms = len(scene.arms)
    err = np.full(n_arms, np.inf)
    for it in range(max_iter):
        kin.update(q, jacobians=True)
        X, J = kin.task_positions(), kin.task_jacobians()
        E = np.asarray(targets, dtype=float) - X
        err = np.linalg.norm(E, axis=1)
        if err.max() < tol:
            return IKResult(q, err, it)
        Jf = J.reshape(3 * n_arms, -1)
        dq = Jf.T @ np.linalg.solve(Jf @ Jf.T + damping**2 * np.eye(3 * n_arms), E.ravel())
        step = np.abs(dq).max()
        if step > max_step:
            dq *= max_step / step
        q = np.clip(q + dq, scene.lower, scene.upper)
    return IKResult(q, np.where(err < tol, err, np.inf), max_iter)
