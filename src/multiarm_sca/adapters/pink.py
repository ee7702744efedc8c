"""Γ as a barrier of pink's differential IK (``pink.barriers.Barrier``).

One barrier row per model: ``h_i(q) = Γ_i(q) − level`` (``level ≥ 1``; pink keeps
``h ≥ 0``), with the exact gradient ∇Γ_i mapped onto pink's tangent space. In pink's QP the
row reads ``∇Γᵀ Δq ≥ −gain·dt·h(q)`` for the displacement Δq of one step of ``dt`` seconds, so
``h`` decays at most by the factor ``1 − gain·dt`` per step and stays ≥ 0 while
``gain·dt < 1``: Γ stays at or above ``level`` (up to the model's accuracy and the
first-order step).

```python
from multiarm_sca.adapters.pink import GammaBarrier
barrier = GammaBarrier(models, configuration.model, level=2.0, gain=10.0)
dq = pink.solve_ik(configuration, tasks, dt, solver="proxqp", barriers=[barrier])
```

The rows are passed to pink's QP scaled to unit norm (the same half-spaces): ∇Γ/dt reaches
10³ in pink's displacement units, next to the unit rows of the joint limits, and proxqp then
reported some feasible problems as primal infeasible.

The pink configuration's model must contain the scene's active joints (1-DoF joints, found by
name: the scene's ``arm/joint`` names, or ``joint_names`` to map them); other joints (a mobile
base, grippers) get zero gradient and are passed through.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

try:
    from pink.barriers import Barrier
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "multiarm_sca.adapters.pink needs pink: pip install 'multiarm-sca[pink]'"
    ) from exc

from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.gamma import GammaModel

#: [rad] how far past a URDF limit a configuration of pink is put back on the limit
LIMIT_SLACK = 1e-4


class GammaBarrier(Barrier):
    """The Γ models of a scene as one pink barrier (``dim = len(models)``).

    Args:
        models: Γ models of one scene (e.g. ``shipped_models(scene)``).
        model: the pinocchio model of pink's ``Configuration``.
        level: the Γ level to stay above (≥ 1). Γ = 1 is the learned boundary; an IK that
            presses against the barrier finds the configurations where the model errs, so the
            default 2 keeps a margin above it.
        gain: barrier gain [1/s] (``gain·dt < 1`` for the discrete guarantee).
        safe_displacement_gain: pink's safe-displacement cost weight (0: none).
        joint_names: the name in ``model`` of each scene joint, scene order (default: the
            scene's own ``arm/joint`` names, as in ``scene.model``).

    Raises:
        ControllerError: no models, models of different scenes, ``level < 1``, or a scene
            joint that is not a 1-DoF joint of ``model``.
    """

    def __init__(
        self,
        models: Sequence[GammaModel],
        model,
        level: float = 2.0,
        gain: float = 10.0,
        safe_displacement_gain: float = 0.0,
        joint_names: Sequence[str] | None = None,
    ):
        models = list(models)
        if not models:
            raise ControllerError("GammaBarrier needs at least one Γ model")
        scene = models[0].scene
        if any(m.scene.fingerprint != scene.fingerprint for m in models):
            raise ControllerError("GammaBarrier: the models belong to different scenes")
        if not (np.isfinite(level) and level >= 1.0):
            raise ControllerError(f"level must be ≥ 1 (Γ = 1 is the boundary), got {level}")
        names = list(joint_names) if joint_names is not None else list(scene.joint_names)
        if len(names) != scene.n_active:
            raise ControllerError(
                f"joint_names has {len(names)} names, scene '{scene.name}' has "
                f"{scene.n_active} active joints"
            )
        idx_q, idx_v = [], []
        for name in names:
            if not model.existJointName(name):
                raise ControllerError(f"joint '{name}' of scene '{scene.name}' is not in the model")
            joint = model.joints[model.getJointId(name)]
            if joint.nq != 1 or joint.nv != 1:
                raise ControllerError(f"joint '{name}' is not a 1-DoF joint (nq {joint.nq})")
            idx_q.append(joint.idx_q)
            idx_v.append(joint.idx_v)
        super().__init__(dim=len(models), gain=gain, safe_displacement_gain=safe_displacement_gain)
        self.models = models
        self.scene = scene
        self.level = float(level)
        self.nv = int(model.nv)
        self._idx_q = np.asarray(idx_q, dtype=np.intp)
        self._idx_v = np.asarray(idx_v, dtype=np.intp)

    def scene_q(self, configuration) -> np.ndarray:
        """The scene's joint vector (n_active,) [rad] of a pink configuration; values past a
        limit by at most :data:`LIMIT_SLACK` (pink steps onto a limit up to its QP tolerance,
        about 1e-6 rad) are
        put on it, larger excursions are left for the model to refuse."""
        q = np.asarray(configuration.q, dtype=float)[self._idx_q]
        clamped, excess = self.scene.limits.clamp(q)
        return clamped if excess <= LIMIT_SLACK else q

    def gamma(self, configuration) -> np.ndarray:
        """Γ_i at the configuration, one per model."""
        q = self.scene_q(configuration)
        return np.array([m.gamma(q) for m in self.models])

    def compute_barrier(self, configuration) -> np.ndarray:
        """h_i(q) = Γ_i(q) − level (≥ 0 on the safe side)."""
        return self.gamma(configuration) - self.level

    def compute_jacobian(self, configuration) -> np.ndarray:
        """∂h_i/∂q in pink's tangent space, (dim, nv): ∇Γ_i on the scene joints' columns."""
        return self._barrier_and_jacobian(configuration)[1]

    def _barrier_and_jacobian(self, configuration) -> tuple[np.ndarray, np.ndarray]:
        """(h (dim,), ∂h/∂q (dim, nv)) from one ``gamma_and_grad`` per model."""
        q = self.scene_q(configuration)
        h = np.empty(self.dim)
        J = np.zeros((self.dim, self.nv))
        for i, m in enumerate(self.models):
            gamma, grad = m.gamma_and_grad(q)
            h[i] = gamma - self.level
            J[i, self._idx_v] = grad
        return h, J

    def compute_qp_inequalities(self, configuration, dt: float = 1e-3):
        """``G Δq ≤ h`` with ``G = −∂h/∂q / dt`` and ``h = gain·α(h(q))`` as pink's
        :class:`~pink.barriers.Barrier`, each row scaled to unit norm (a row with zero gradient
        is kept as is: it constrains nothing where h ≥ 0)."""
        value, J = self._barrier_and_jacobian(configuration)
        G = -J / dt
        h = np.array([self.gain[i] * self.gain_function(value[i]) for i in range(self.dim)])
        norm = np.linalg.norm(G, axis=1)
        scale = np.where(norm > 0, 1.0 / np.where(norm > 0, norm, 1.0), 1.0)
        return G * scale[:, None], h * scale
