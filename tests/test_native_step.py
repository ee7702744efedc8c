"""The compiled kinematics and control step (cpp/include/multiarm_sca/{kinematics,step}.hpp,
runtime/native_step.py) against Pinocchio and the Python step."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from multiarm_sca.runtime import native_step
from multiarm_sca.runtime.native_step import NativeKinematics, Unsupported, kinematic_tree
from multiarm_sca.scene import load_scene
from multiarm_sca.scene.joints import JointOrder
from multiarm_sca.scene.keypoints import KeyPoints

needs_step = pytest.mark.skipif(
    not native_step.step_available(), reason="multiarm_sca_native not built with the step"
)
SCENES = (
    "panda-pair",
    "examples/scenes/baxter-arms.toml",  # scene order differs from Pinocchio's
    "examples/scenes/mixed-trio.toml",  # three arms, 20 joints
    "examples/scenes/panda-ur5.toml",  # 7 + 6 joints
    "examples/scenes/xarm7-kinova.toml",
)


def _agree(python_kin, native_kin, Q, atol=1e-12) -> None:
    for q in Q:
        python_kin.update(q, jacobians=True)
        native_kin.update(q, jacobians=True)
        for got, want in (
            (native_kin.features(), python_kin.features()),
            (native_kin.feature_jacobian(), python_kin.feature_jacobian()),
            (native_kin.task_positions(), python_kin.task_positions()),
            (native_kin.task_jacobians(False), python_kin.task_jacobians(False)),
            (native_kin.task_jacobians(True), python_kin.task_jacobians(True)),
        ):
            np.testing.assert_allclose(got, want, rtol=0, atol=atol)
        native_kin.update(q, jacobians=False)  # positions only: the same φ
        np.testing.assert_allclose(native_kin.features(), python_kin.features(), atol=atol)


@needs_step
@pytest.mark.parametrize("name", SCENES)
def test_kinematics_agree_with_pinocchio(name):
    """φ, ∂φ/∂q, task positions and (position and twist) task Jacobians to 1e-12 of the
    Pinocchio-based scene kinematics on random q, on scenes of 12–20 joints, 2–3 arms and
    permuted joint orders."""
    scene = load_scene(name)
    rng = np.random.default_rng(7)
    Q = rng.uniform(scene.lower, scene.upper, size=(25, scene.n_active))
    _agree(scene.kinematics(), NativeKinematics(scene), Q)


def _toy_scene():
    """A chain of every supported joint kind (unaligned revolute and prismatic, PX, RY) with
    a base frame that is not the world, in a permuted scene order: a stand-in for a scene
    (the attributes kinematic_tree reads) and its Pinocchio reference."""
    model = pin.Model()
    rng = np.random.default_rng(3)

    def placement():
        return pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))

    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    j1 = model.addJoint(0, pin.JointModelRevoluteUnaligned(axis), placement(), "j1")
    j2 = model.addJoint(j1, pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8])),
                        placement(), "j2")  # fmt: skip
    j3 = model.addJoint(j2, pin.JointModelPX(), placement(), "j3")
    j4 = model.addJoint(j1, pin.JointModelRY(), placement(), "j4")  # a branch
    fids = []
    for k, j in enumerate((j1, j2, j3, j4, j3, j4)):
        fids.append(model.addFrame(pin.Frame(f"f{k}", j, 0, placement(), pin.FrameType.OP_FRAME)))
    base = placement()
    kp = KeyPoints(
        frame_ids=np.array(fids[:4]), arm=np.zeros(4, dtype=np.intp), support=np.zeros((4, 4)),
        task_frame_ids=np.array(fids[4:]), task_support=np.zeros((2, 4)),
        base_rotation=base.rotation, base_translation=base.translation,
    )  # fmt: skip
    order = JointOrder(np.array([2, 0, 3, 1]))
    scene = SimpleNamespace(model=model, n_active=4, order=order, key_points=kp, arms=[0, 1])
    return scene, model, order, kp


@needs_step
def test_kinematics_of_every_joint_kind_agree_with_pinocchio():
    """Unaligned revolute and prismatic joints, a branch, a rotated and shifted base frame and
    a permuted joint order: features and frame Jacobians equal Pinocchio's to 1e-12."""
    scene, model, order, kp = _toy_scene()
    nk = NativeKinematics(scene)
    data = model.createData()
    rng = np.random.default_rng(4)
    R, t = kp.base_rotation, kp.base_translation
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for q in rng.uniform(-2, 2, size=(10, 4)):
        q_pin = order.to_pinocchio(q)
        pin.computeJointJacobians(model, data, q_pin)
        pin.updateFramePlacements(model, data)
        nk.update(q, jacobians=True)
        phi = np.concatenate([(data.oMf[int(f)].translation - t) @ R for f in kp.frame_ids])
        jac = np.vstack([
            R.T @ pin.getFrameJacobian(model, data, int(f), lwa)[:3] for f in kp.frame_ids
        ])[:, order.perm]  # fmt: skip
        task = np.array([
            pin.getFrameJacobian(model, data, int(f), lwa) for f in kp.task_frame_ids
        ])[:, :, order.perm]  # fmt: skip
        np.testing.assert_allclose(nk.features(), phi, rtol=0, atol=1e-12)
        np.testing.assert_allclose(nk.feature_jacobian(), jac, rtol=0, atol=1e-12)
        np.testing.assert_allclose(nk.task_jacobians(True), task, rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            nk.task_positions(),
            np.array([data.oMf[int(f)].translation for f in kp.task_frame_ids]), rtol=0, atol=1e-12,
        )  # fmt: skip


def test_unsupported_joints_are_named():
    """A joint of more than one degree of freedom makes the compiled kinematics unavailable,
    with the joint type in the reason."""
    scene, model, _, _ = _toy_scene()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    scene.n_active = model.nq
    with pytest.raises(Unsupported, match="nq=8, nv=7"):
        kinematic_tree(scene)
    with pytest.raises(Unsupported, match="JointModelSpherical"):
        native_step._joint(pin.JointModelSpherical())
    with pytest.raises(Unsupported, match="JointModelFreeFlyer"):
        native_step._joint(pin.JointModelFreeFlyer())
    with pytest.raises(Unsupported, match="JointModelRUBZ has 2"):
        native_step._joint(pin.JointModelRUBZ())


@needs_step
@pytest.mark.parametrize("distances", [False, True])
def test_gamma_from_q_in_one_call_agrees_with_numpy(distances):
    """GammaModel.gamma and gamma_and_grad from q run the compiled kinematics and Γ in one
    call; they agree with the numpy path (Pinocchio kinematics) to 1e-9 relative in float64
    and within the float32 path's bounds in float32, on two scenes."""
    from multiarm_sca.bench.models import synthetic_model
    from multiarm_sca.runtime.gamma import GammaModel

    for name in ("panda-pair", "examples/scenes/baxter-arms.toml"):
        scene = load_scene(name)
        compiled = synthetic_model(scene, 300, seed=1, distances=distances)
        assert compiled._nkin is not None and compiled.copy()._nkin is not None
        numpy_ = GammaModel(scene, compiled.model_file, native=False)
        rng = np.random.default_rng(2)
        for q in rng.uniform(scene.lower, scene.upper, size=(10, scene.n_active)):
            g, grad = compiled.gamma_and_grad(q, "float64")
            g0, grad0 = numpy_.gamma_and_grad(q, "float64")
            scale = max(1.0, abs(g0))
            assert abs(g - g0) <= 1e-9 * scale
            np.testing.assert_allclose(grad, grad0, rtol=0, atol=1e-9 * max(1, abs(grad0).max()))
            assert compiled.gamma(q, "float64") == pytest.approx(g0, rel=1e-9, abs=1e-9)
            g32, grad32 = compiled.gamma_and_grad(q, "float32")
            assert abs(g32 - g0) <= 1e-5 * scale
            np.testing.assert_allclose(grad32, grad0, rtol=0, atol=1e-4 * max(1, abs(grad0).max()))
        with pytest.raises(Exception, match="shape"):
            compiled.gamma_and_grad(np.zeros(scene.n_active + 1))
