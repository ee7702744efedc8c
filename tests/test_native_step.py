"""The compiled kinematics and control step (cpp/include/multiarm_sca/{kinematics,step}.hpp,
runtime/native_step.py) against Pinocchio and the Python step."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

import _nearfield_step_vectors
import _runtime_helpers
import _step_vectors
from multiarm_sca.runtime import native_step
from multiarm_sca.runtime.gamma import GammaModel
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
        # off the common path the scene's own check decides: its errors, other array types
        from multiarm_sca.scene import JointVectorError

        with pytest.raises(JointVectorError, match="shape"):
            compiled.gamma_and_grad(np.zeros(scene.n_active + 1))
        bad = scene.upper + 0.1
        with pytest.raises(JointVectorError, match="limit"):
            compiled.gamma_and_grad(bad)
        with pytest.raises(JointVectorError, match="limit"):
            compiled.gamma(bad)
        with pytest.raises(JointVectorError):
            compiled.gamma(np.full(scene.n_active, np.nan))
        q = scene.home
        want = compiled.gamma_and_grad(q)
        for other in (list(q), np.repeat(q, 2)[::2]):  # a list, a strided view
            got = compiled.gamma_and_grad(other)
            assert got[0] == pytest.approx(want[0], rel=1e-12)
            assert compiled.gamma(other) == pytest.approx(want[0], rel=1e-6)


# ---------------------------------------------------------------------- the control step
STEP_SCENES = ("panda-pair", "examples/scenes/baxter-arms.toml", "examples/scenes/mixed-trio.toml")


def _step_setup(name: str, twist: bool):
    """A scene, two models (a Γ bump on the path of an approach, a synthetic ψ model with
    distances) and the approach command (zero angular rates with ``twist``)."""
    from _runtime_helpers import approach_velocity, bump_model, rollout
    from multiarm_sca.bench.models import synthetic_model
    from multiarm_sca.runtime.controller import SelfCollisionController

    scene = load_scene(name)
    xdot = approach_velocity(scene, 0.3)
    free = SelfCollisionController(scene, [], dt=0.002, native=False)
    path, _ = rollout(free, scene.home, xdot, 200)
    bump = bump_model(scene, path[160], scene.home, gamma_far=3.0, gamma_center=0.5)
    models = [bump, synthetic_model(scene, 200, seed=2, distances=True)]
    if twist:
        xdot = np.hstack([xdot, np.zeros_like(xdot)])
    return scene, models, xdot


def _pair(scene, models, twist, **kw):
    from multiarm_sca.runtime.controller import SelfCollisionController

    # the velocity QP (the limits' box and rows: test_limits.py)
    opts = {"dt": 0.002, "twist": twist, "precision": "float64", "eps_abs": 1e-12,
            "limits": False, **kw}  # fmt: skip
    py = SelfCollisionController(scene, models, native=False, **opts)
    cc = SelfCollisionController(scene, models, native=True, **opts)
    assert cc.compiled and not py.compiled and cc.compiled_reason == ""
    return py, cc


def _same_qp(py, cc, atol=1e-12) -> None:
    for name in ("H", "g", "A", "b", "C", "l", "u", "l_box", "u_box"):
        np.testing.assert_allclose(
            getattr(cc._qp, name), getattr(py._qp, name), rtol=1e-12, atol=atol, err_msg=name
        )


@needs_step
@pytest.mark.parametrize("twist", [False, True])
@pytest.mark.parametrize("name", STEP_SCENES)
def test_compiled_step_gives_the_python_velocity(name, twist):
    """The compiled step builds the same QP as the Python step (H, g, A, b, C, bounds, box to
    1e-12) and returns the same q̇ (1e-8, both solved to eps_abs 1e-12) and Γ, along a closed
    loop that drives into a Γ bump (barrier rows active) and at random configurations (cold
    starts after each jump), with position and twist tasks, on three scenes."""
    scene, models, xdot = _step_setup(name, twist)
    py, cc = _pair(scene, models, twist)
    q, active = scene.home.copy(), 0
    for _ in range(220):
        rp, rc = py.step(q, xdot), cc.step(q, xdot)
        assert rp.status == rc.status == "solved"
        np.testing.assert_allclose(rc.gamma, rp.gamma, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(rc.qdot, rp.qdot, rtol=0, atol=1e-8)
        np.testing.assert_allclose(rc.task_error, rp.task_error, rtol=0, atol=1e-8)
        _same_qp(py, cc)
        C, u = cc._qp.C[: len(models), : scene.n_active], cc._qp.u[: len(models)]
        active += int(np.any(np.abs(C @ rc.qdot - u) < 1e-7))
        q = np.clip(q + 0.002 * rp.qdot, scene.lower, scene.upper)
    assert active >= 20  # the barrier shaped the motion, not only the task
    rng = np.random.default_rng(5)
    for q in rng.uniform(scene.lower, scene.upper, size=(15, scene.n_active)):
        rp, rc = py.step(q, 3 * xdot), cc.step(q, 3 * xdot)
        assert rp.status == rc.status
        np.testing.assert_allclose(rc.qdot, rp.qdot, rtol=0, atol=1e-8)
        _same_qp(py, cc)


class _Source:
    """A clearance source of fixed distance [m] and gradient."""

    def __init__(self, d: float, grad: np.ndarray):
        self.d, self.grad = d, grad

    def clearance_and_grad(self, q):
        return self.d, self.grad.copy()


@needs_step
def test_clearance_rows_from_python_and_the_fallback():
    """Clearance sources keep the compiled step (their rows are filled in Python between the
    compiled evaluation and the solve): the same q̇ as Python; two sources demanding opposite
    motions make the control QP infeasible, and both paths return the Python fallback's q̇;
    a non-finite clearance stops both (q̇ = 0); the next step solves again."""
    scene, models, xdot = _step_setup("panda-pair", False)
    e = np.zeros(scene.n_active)
    e[1] = 1.0
    near = _Source(0.05, e)
    py, cc = _pair(scene, models, False, clearance=[near])
    q = scene.home
    for _ in range(3):
        rp, rc = py.step(q, xdot), cc.step(q, xdot)
        assert rp.status == rc.status == "solved" and rc.clearance == 0.05
        np.testing.assert_allclose(rc.qdot, rp.qdot, rtol=0, atol=1e-8)
        _same_qp(py, cc)
    opposite = [_Source(0.0, e), _Source(0.0, -e)]
    py, cc = _pair(scene, models, False, clearance=opposite, eps_abs=1e-9)
    rp, rc = py.step(q, xdot), cc.step(q, xdot)
    assert rp.status == rc.status == "fallback"
    assert rc.solver.split(";")[0] == rp.solver.split(";")[0]  # the same refusal
    np.testing.assert_allclose(rc.qdot, rp.qdot, rtol=0, atol=1e-8)
    py, cc = _pair(scene, models, False, clearance=[near])
    near.d = np.nan
    rp, rc = py.step(q, xdot), cc.step(q, xdot)
    assert rp.status == rc.status == "zero" and rc.solver == rp.solver == "non-finite d"
    assert not rc.qdot.any()
    near.d = 0.05
    assert cc.step(q, xdot).status == "solved"


@needs_step
def test_non_finite_gamma_in_the_compiled_step_stops_the_arms():
    """A model whose Γ overflows (coefficients of 1e308) gives status zero on both paths."""
    from multiarm_sca.runtime.gamma import GammaModel

    scene = load_scene("panda-pair")
    phi = scene.features(scene.home)[scene.feature_columns([0, 1])]
    huge = GammaModel.from_arrays(scene, np.stack([phi, phi]), np.array([1e308, 1e308]), 1.0)
    py, cc = _pair(scene, [huge], False)
    x = np.zeros((2, 3))
    rp, rc = py.step(scene.home, x), cc.step(scene.home, x)
    assert rp.status == rc.status == "zero" and rc.solver == rp.solver == "non-finite Γ"


@needs_step
def test_compiled_reset_and_warm_start():
    """reset() makes the next compiled step exactly a new controller's first; a jump in q
    drops the warm start as in Python."""
    scene, models, xdot = _step_setup("panda-pair", False)
    _, cc = _pair(scene, models, False)
    q = scene.home
    first = cc.step(q, xdot)
    for _ in range(3):
        cc.step(q, 2 * xdot)
    assert cc._solver._ready
    cc.reset()
    assert not cc._solver._ready
    np.testing.assert_array_equal(cc.step(q, xdot).qdot, first.qdot)
    _, fresh = _pair(scene, models, False)
    far = scene.lower + 0.3 * (scene.upper - scene.lower)
    np.testing.assert_array_equal(cc.step(far, xdot).qdot, fresh.step(far, xdot).qdot)
    # a q slightly past a limit is clamped as in Python, a list is checked in Python
    py, cc = _pair(scene, models, False)
    past = scene.home.copy()
    past[0] = scene.upper[0] + 5e-4
    rp, rc = py.step(past, xdot), cc.step(past, xdot)
    assert rc.q_clamped == rp.q_clamped == pytest.approx(5e-4) and rc.status == "solved"
    np.testing.assert_allclose(rc.qdot, rp.qdot, rtol=0, atol=1e-8)
    np.testing.assert_allclose(cc.step(list(past), xdot).qdot, rc.qdot, rtol=0, atol=1e-8)
    assert cc.step(scene.upper + 1.0, xdot).status == "zero"


@needs_step
def test_compiled_step_switches(monkeypatch):
    """native=None uses the compiled step when it can and says why not otherwise; native=True
    refuses what it cannot run; MULTIARM_SCA_NATIVE=0 and native=False keep Python."""
    from multiarm_sca.runtime.controller import SelfCollisionController
    from multiarm_sca.runtime.errors import ControllerError
    from multiarm_sca.runtime.gamma import GammaModel
    from multiarm_sca.runtime.nearfield import NearField

    scene, models, _ = _step_setup("panda-pair", False)
    assert SelfCollisionController(scene, models).compiled
    assert SelfCollisionController(scene, []).compiled  # no model: the task QP alone
    off = SelfCollisionController(scene, models, native=False)
    assert not off.compiled and "switched off" in off.compiled_reason
    nf = NearField(scene)  # the compiled near field runs inside the compiled step
    assert SelfCollisionController(scene, models, near_field=nf).compiled == nf.step_ready
    nf = NearField(scene, native=False)  # its Python path needs the Python step
    ctrl = SelfCollisionController(scene, models, near_field=nf)
    assert not ctrl.compiled and "near field" in ctrl.compiled_reason
    with pytest.raises(ControllerError, match="compiled step is not available: the near field"):
        SelfCollisionController(scene, models, near_field=nf, native=True)
    numpy_model = GammaModel(scene, models[0].model_file, native=False)
    ctrl = SelfCollisionController(scene, [numpy_model])
    assert not ctrl.compiled and "model 0 has no compiled evaluator" in ctrl.compiled_reason
    monkeypatch.setenv("MULTIARM_SCA_NATIVE", "0")
    ctrl = SelfCollisionController(scene, models)
    assert not ctrl.compiled and "MULTIARM_SCA_NATIVE=0" in ctrl.compiled_reason


# ---------------------------------------------------------------------- shared vectors
STEP_VECTORS = Path(__file__).resolve().parents[1] / "cpp" / "tests" / "vectors"


def _load(name: str) -> dict[str, np.ndarray]:
    with np.load(STEP_VECTORS / "step" / name) as npz:
        return {k: npz[k] for k in npz.files}


@pytest.mark.parametrize("key", sorted(_step_vectors.SCENES))
def test_committed_kinematics_vectors_are_the_python_truth(key):
    """The committed tree is today's extraction of the scene, the expected kinematics are
    today's Pinocchio values at the stored q (1e-12) and, for panda-pair, the models' Γ(q)
    and ∇Γ(q) today's numpy values; the compiled kinematics agree on them."""
    scene = load_scene(_step_vectors.SCENES[key])
    v = _load(f"{key}.kinematics.npz")
    for name, want in kinematic_tree(scene).items():
        np.testing.assert_array_equal(v[name], want, err_msg=name)
    gm = _step_vectors.models(scene, STEP_VECTORS) if key == "panda-pair" else []
    rng = np.random.default_rng(0)
    now = _step_vectors.kinematics_vectors(scene, rng, gm)  # other q: recompute at the stored
    kin = scene.kinematics()
    nk = NativeKinematics(scene) if native_step.step_available() else None
    for i, q in enumerate(v["q"]):
        kin.update(q, jacobians=True)
        got = {
            "phi": kin.features(), "jac": kin.feature_jacobian().ravel(),
            "task_pos": kin.task_positions().ravel(), "task_jac": kin.task_jacobians(True).ravel(),
        }  # fmt: skip
        for k, val in got.items():
            np.testing.assert_allclose(val, v[k][i], rtol=0, atol=1e-12, err_msg=k)
        for name, model in zip(_step_vectors.STEP_MODELS, gm, strict=False):  # (panda-pair)
            g, grad = model.gamma_and_grad(q, "float64")
            assert g == pytest.approx(v[f"gamma_{name}"][i], rel=1e-12, abs=1e-12)
            np.testing.assert_allclose(grad, v[f"grad_{name}"][i], rtol=1e-10, atol=1e-12)
        if nk is not None:
            nk.update(q, jacobians=True)
            np.testing.assert_allclose(nk.features(), v["phi"][i], rtol=0, atol=1e-12)
            np.testing.assert_allclose(nk.feature_jacobian().ravel(), v["jac"][i], atol=1e-12)
    assert set(now) == set(v)


def test_committed_step_vectors_are_the_python_truth():
    """The Python step (numpy evaluator) gives the committed q̇ (1e-8), Γ and Γ-row bounds
    at the stored states; so does the compiled step where it is built."""
    from multiarm_sca.runtime.controller import SelfCollisionController

    scene = load_scene("panda-pair")
    v = _load("step.npz")
    gm = _step_vectors.models(scene, STEP_VECTORS)
    paths = [False] + ([True] if native_step.step_available() else [])
    for native in paths:
        models = gm if not native else [GammaModel(scene, m.model_file) for m in gm]
        ctrl = SelfCollisionController(
            scene, models, dt=0.002, precision="float64", eps_abs=1e-12, native=native,
            limits=False,
        )  # fmt: skip
        np.testing.assert_array_equal(ctrl.bounds.kappa, v["kappa"])
        for i, q in enumerate(v["q"]):
            ctrl.reset()
            res = ctrl.step(q, v["xdot"][i].reshape(2, 3))
            assert res.status == "solved"
            np.testing.assert_allclose(res.qdot, v["qdot"][i], rtol=0, atol=1e-8)
            np.testing.assert_allclose(res.gamma, v["gamma"][i], rtol=1e-12)
            np.testing.assert_allclose(ctrl._qp.u[:2], v["u"][i], rtol=1e-12)


def test_committed_nearfield_step_vectors_are_the_python_truth():
    """The committed near field (hulls, pairs, frames) and settings are today's, and replaying
    the committed path, the Python step (and the compiled step where it is built with the near
    field) gives the committed near-field rows, QP rows and q̇ at every step (1e-9)."""
    from multiarm_sca.runtime import native as native_mod

    scene = load_scene("panda-pair")
    v = _load(_nearfield_step_vectors.FILE)
    ctrl = _nearfield_step_vectors.controller(scene)
    nf = ctrl.near_field
    ev = nf.evaluator_arrays()
    np.testing.assert_array_equal(np.concatenate(ev.pop("hulls")), v["hull_points"])
    for k, want in ev.items():
        np.testing.assert_array_equal(v[k], want, err_msg=k)
    joints, placement = nf.hull_frames()
    np.testing.assert_array_equal(v["hull_joint"], joints)
    np.testing.assert_array_equal(v["hull_placement"], placement)
    np.testing.assert_array_equal(v["kappa"], ctrl.bounds.kappa)
    np.testing.assert_array_equal(v["pair_margin"], ctrl._pair_margin)
    compiled = (
        native_step.step_available()
        and hasattr(native_mod.module(), "NearFieldEvaluator")
        and hasattr(native_mod.module().NearFieldEvaluator, "attach_step")
    )
    ctrls = [ctrl] + ([_nearfield_step_vectors.controller(scene, True)] if compiled else [])
    assert int((v["count"] > 0).sum()) >= 10
    for c in ctrls:
        assert c.compiled == (c is not ctrl)
        for i, q in enumerate(v["q"]):
            r = _nearfield_step_vectors.replay(c, q, v["xdot"][i].reshape(2, 6))
            assert r["status"] == "solved" and r["count"] == v["count"][i]
            k = r["count"]
            np.testing.assert_array_equal(r["pair"][:k], v["pair"][i, :k])
            np.testing.assert_allclose(r["distance"][:k], v["distance"][i, :k], atol=1e-9)
            n = scene.n_active
            np.testing.assert_allclose(r["grad"][: k * n], v["grad"][i, : k * n], atol=1e-9)
            np.testing.assert_allclose(r["C"], v["C"][i], rtol=0, atol=1e-9)
            np.testing.assert_allclose(r["u"], v["u"][i], rtol=0, atol=1e-9)
            np.testing.assert_allclose(r["qdot"], v["qdot"][i], rtol=0, atol=1e-9)


def test_step_scene_file_is_todays_scene(tmp_path):
    """The committed step scene file (read by the C++ tests) is what save_step_scene writes
    for panda-pair today: its tree, limits and fingerprint."""
    scene = load_scene("panda-pair")
    path = native_step.save_step_scene(scene, tmp_path / "pp.npz")
    with np.load(path) as now, np.load(STEP_VECTORS / "step" / "panda-pair.step.npz") as kept:
        assert set(now.files) == set(kept.files)
        for k in now.files:
            np.testing.assert_array_equal(now[k], kept[k], err_msg=k)
        assert str(now["scene_fingerprint"]) == scene.fingerprint


def test_without_the_compiled_step_everything_runs_in_python(monkeypatch):
    """An extension without the kinematics and step (or none at all): GammaModel evaluates
    from q with the Pinocchio kinematics, the controller runs the Python step and says why;
    native=True refuses with the reason."""
    from multiarm_sca.runtime.controller import SelfCollisionController
    from multiarm_sca.runtime.errors import ControllerError

    monkeypatch.setattr(native_step, "step_available", lambda: False)
    scene = load_scene("panda-pair")
    rng = np.random.default_rng(0)
    model = GammaModel(scene, _runtime_helpers.synthetic_model_file(scene, rng))
    assert model._nkin is None
    g, grad = model.gamma_and_grad(scene.home)
    assert np.isfinite(g) and grad.shape == (scene.n_active,)
    ctrl = SelfCollisionController(scene, [model])
    assert not ctrl.compiled and "not built with the control step" in ctrl.compiled_reason
    assert ctrl.step(scene.home, np.zeros((2, 3))).status == "solved"
    with pytest.raises(ControllerError, match="not built with the control step"):
        SelfCollisionController(scene, [model], native=True)
