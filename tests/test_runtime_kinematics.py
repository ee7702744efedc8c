"""Kinematics on every built-in scene: the stacked task Jacobians equal the per-arm ones and
the derivative of the task positions, the joint rule's fast path agrees with its slow path, a
getter before its update is refused, and a three-arm controller with one model per arm pair."""

from __future__ import annotations

import numpy as np
import pytest

from _runtime_helpers import synthetic_model_file
from multiarm_sca.runtime import GammaModel, SelfCollisionController
from multiarm_sca.scene import LIMIT_TOL, JointVectorError, SceneError, load_scene


@pytest.mark.parametrize("name", ["panda-pair", "baxter", "panda-trio"])
@pytest.mark.parametrize("twist", [False, True])
def test_task_jacobians_equal_the_scene(name, twist):
    scene = load_scene(name)
    kin = scene.kinematics()
    rows = 6 if twist else 3
    out = np.empty((len(scene.arms) * rows, scene.n_active))
    rng = np.random.default_rng(0)
    for q in rng.uniform(scene.lower, scene.upper, size=(3, scene.n_active)):
        kin.update(q, jacobians=True)
        kin.task_jacobian_into(out, twist)
        expected = kin.task_jacobians(twist)
        assert expected.shape == (len(scene.arms), rows, scene.n_active)
        np.testing.assert_allclose(out, expected.reshape(-1, scene.n_active), atol=1e-14)


def test_getters_need_their_update(panda_pair):
    kin = panda_pair.kinematics()
    with pytest.raises(SceneError, match="update"):
        kin.features()
    kin.update(panda_pair.home)
    kin.features()
    with pytest.raises(SceneError, match="jacobians=True"):
        kin.feature_jacobian()


def test_joint_jacobian_views_follow_every_pass(panda_pair, rng):
    """φ and ∂φ/∂q read Pinocchio's joint Jacobians through views made once; they equal the
    results of reading ``data.J`` after each pass (the fallback when it is not a view)."""
    kin, ref = panda_pair.kinematics(), panda_pair.kinematics()
    assert kin._J_views is not None
    ref._J_views = None
    for q in rng.uniform(panda_pair.lower, panda_pair.upper, size=(4, panda_pair.n_active)):
        kin.update(q, jacobians=True)
        phi, jac = kin.features(), kin.feature_jacobian()
        ref.update(q, jacobians=True)
        phi_r, jac_r = ref.features(), ref.feature_jacobian()
        np.testing.assert_array_equal(phi, phi_r)
        np.testing.assert_array_equal(jac, jac_r)
        np.testing.assert_array_equal(kin.task_jacobians(), ref.task_jacobians())


def test_task_jacobian_is_the_derivative_of_the_task_position(panda_pair, rng):
    kin = panda_pair.kinematics()
    q = rng.uniform(panda_pair.lower + 0.1, panda_pair.upper - 0.1)
    kin.update(q, jacobians=True)
    J = kin.task_jacobians().reshape(-1, panda_pair.n_active).copy()
    h = 1e-6
    fd = np.empty_like(J)
    for j in range(panda_pair.n_active):
        e = np.zeros(panda_pair.n_active)
        e[j] = h
        kin.update(q + e)
        plus = kin.task_positions().ravel()
        kin.update(q - e)
        fd[:, j] = (plus - kin.task_positions().ravel()) / (2 * h)
    np.testing.assert_allclose(J, fd, atol=1e-8)


def test_joint_rule_single_and_batch_agree(panda_pair):
    """``limits.check`` (one vector, fast path) and ``limits.check_batch`` accept and refuse the
    same vectors, with the same message naming the joint."""
    limits = panda_pair.limits
    lo, hi = panda_pair.lower, panda_pair.upper
    for q in (panda_pair.home, lo.copy(), hi.copy(), hi + 0.5 * LIMIT_TOL):
        np.testing.assert_array_equal(limits.check(q), q)
        np.testing.assert_array_equal(limits.check_batch(q[None])[0], q)
    bad = [hi + 2 * LIMIT_TOL, lo - 1e-3, np.r_[np.nan, panda_pair.home[1:]]]
    for q in bad:
        with pytest.raises(JointVectorError) as one:
            limits.check(q)
        with pytest.raises(JointVectorError) as batch:
            limits.check_batch(q[None], "q")
        assert str(one.value) == str(batch.value)
        assert panda_pair.joint_names[int(np.argmax(~np.isfinite(q) | (q > hi) | (q < lo)))] in str(
            one.value
        )
    with pytest.raises(JointVectorError, match="shape"):
        limits.check(panda_pair.home[:3])


def test_three_arms_with_one_model_per_pair():
    trio = load_scene("panda-trio")
    rng = np.random.default_rng(4)
    names = [(trio.arms[a].name, trio.arms[b].name) for a, b in trio.arm_pairs]
    models = [
        GammaModel.from_model_file(trio, synthetic_model_file(trio, rng, n_sv=80, arms=arms))
        for arms in names
    ]
    ctrl = SelfCollisionController(trio, models, keep_duals=True)
    q = 0.5 * (trio.lower + trio.upper) + 0.05  # the middle of the joint ranges
    xdot = 0.05 * rng.normal(size=(3, 3))
    res = ctrl.step(q, xdot)
    assert res.status == "solved" and res.gamma.shape == (3,)
    qp = ctrl.build_qp(q, xdot)
    for row, (a, b) in zip(qp.C, trio.arm_pairs, strict=True):
        others = next(k for k in range(3) if k not in (a, b))
        np.testing.assert_array_equal(row[trio.arms[others].index], 0.0)
        assert np.abs(row[: trio.n_active]).sum() > 0
    # the controller evaluates in float32 (its default)
    np.testing.assert_allclose(res.gamma, [m.gamma(q, "float32") for m in models], atol=1e-12)
    assert qp.violation(ctrl.last_solve.x) < 1e-8
