"""Helpers of the runtime tests: Γ models built from known arrays."""

from __future__ import annotations

import numpy as np

from multiarm_sca.runtime.model_file import ModelFile


def synthetic_model_file(scene, rng, n_sv: int = 50, arms=("left", "right"), **overrides):
    """A valid model file for ``scene``: support vectors are scaled features of random
    configurations, coefficients random with both signs."""
    cols = scene.feature_columns(list(arms))
    Q = rng.uniform(scene.lower, scene.upper, size=(max(n_sv, 20), scene.n_active))
    F = scene.features(Q)[:, cols]
    mean, scale = F.mean(axis=0), F.std(axis=0) + 0.05
    X = (F - mean) / scale
    fields = dict(
        support_vectors=X[:n_sv].copy(),
        coef=rng.normal(size=n_sv),
        rbf_gamma=0.1,
        bias=0.3,
        offset=0.05,
        feature_mean=mean,
        feature_scale=scale,
        feature_columns=cols,
        arms=tuple(arms),
        scene_fingerprint=scene.fingerprint,
        metadata={"scene": scene.name, "feature_spec": scene.feature_spec()},
    )
    fields.update(overrides)
    return ModelFile(**fields)


def bump_model(scene, q_center, q_start, gamma_far=3.0, gamma_center=0.5, start_kernel=0.05):
    """Γ = gamma_far − (gamma_far − gamma_center)·exp(−γ‖φ − φ(q_center)‖²) on the features of
    the first two arms [m], γ chosen so that the kernel is ``start_kernel`` at ``q_start``."""
    from multiarm_sca.runtime import GammaModel

    cols = scene.feature_columns([0, 1])
    center = scene.features(q_center)[cols]
    d2 = float(((scene.features(q_start)[cols] - center) ** 2).sum())
    return GammaModel.from_arrays(
        scene,
        center[None],
        np.array([gamma_center - gamma_far]),
        rbf_gamma=-np.log(start_kernel) / d2,
        bias=gamma_far - 1.0,
    )


def approach_velocity(scene, speed=0.2):
    """Task velocities that drive the first two arms' task frames towards each other."""
    kin = scene.kinematics()
    kin.update(scene.home)
    p = kin.task_positions()
    d = p[1] - p[0]
    d /= np.linalg.norm(d)
    xdot = np.zeros((len(scene.arms), 3))
    xdot[0], xdot[1] = speed * d, -speed * d
    return xdot


def rollout(ctrl, q, xdot, steps, dt=0.002):
    """Integrate q̇ of ``ctrl`` for ``steps`` periods of ``dt`` [s] from q, with a constant
    command; return the configurations (steps + 1, n) and the step results."""
    qs, results = [q.copy()], []
    for _ in range(steps):
        res = ctrl.step(q, xdot)
        q = np.clip(q + dt * res.qdot, ctrl.scene.lower, ctrl.scene.upper)
        qs.append(q.copy())
        results.append(res)
    return np.array(qs), results
