"""Acceleration and jerk limits: the table and the scene file's overrides, the bounded box, the
controller's state (reset, measured q̇), the invariant with the limits, and safety first."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from multiarm_sca import scene as scene_package
from multiarm_sca.runtime import ControllerError, SelfCollisionController
from multiarm_sca.runtime.limits import MotionLimits, VelocityBounds
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import SceneError, load_scene
from multiarm_sca.scene.motion_limits import arm_limits, family
from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

PANDA_TOML = Path(scene_package.__file__).parent / "scenes" / "panda-pair.toml"

PANDA_ACC = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
PANDA_JERK = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
DT = 0.002


@pytest.fixture(scope="module")
def close_q(panda_pair):
    """A free configuration of panda-pair with the hands ~15 cm apart (a close-work start)."""
    return close_work_episode(ScenarioBuilder(panda_pair), 3).q0.copy()


def test_the_panda_has_its_datasheet_limits(panda_pair):
    np.testing.assert_array_equal(panda_pair.acceleration_limit, PANDA_ACC * 2)
    np.testing.assert_array_equal(panda_pair.jerk_limit, PANDA_JERK * 2)


def test_table_by_urdf_and_the_default_rule():
    assert family("x/ur5_robot.urdf") == "ur" and family("ur10e.urdf") == "ur"
    assert family("panda.urdf") == "panda" and family("z1.urdf") is None
    joints = ["shoulder_pan_joint", "elbow_joint"]
    a, j = arm_limits("ur5_robot.urdf", joints, np.array([3.15, 3.15]))
    np.testing.assert_array_equal(a, [5.0, 5.0])
    np.testing.assert_array_equal(j, [250.0, 250.0])  # default rule 50·a
    a, j = arm_limits("z1.urdf", ["joint1"], np.array([2.0]))
    np.testing.assert_allclose(a, [5.0])  # default rule 2.5·v
    np.testing.assert_allclose(j, [250.0])


def _panda_toml(tmp_path, extra: str) -> str:
    """panda-pair with ``extra`` keys in its right arm (a new file each time: scenes are
    cached by path)."""
    text = PANDA_TOML.read_text()
    marker = 'name = "right"\nrobot = "right"\n'
    assert marker in text
    path = tmp_path / f"limits-{abs(hash(extra))}.toml"
    path.write_text(text.replace(marker, marker + extra))
    return str(path)


def test_scene_file_overrides_per_arm_and_joint(tmp_path):
    sc = load_scene(_panda_toml(tmp_path, "acceleration = { panda_joint2 = 3.0 }\njerk = 900.0\n"))
    acc, jerk = sc.acceleration_limit, sc.jerk_limit
    np.testing.assert_array_equal(acc[:7], PANDA_ACC)  # the left arm keeps the table
    assert acc[8] == 3.0 and acc[7] == 15.0
    np.testing.assert_array_equal(jerk[7:], 900.0)
    sc = load_scene(_panda_toml(tmp_path, "acceleration = [1, 2, 3, 4, 5, 6, 7]\n"))
    np.testing.assert_array_equal(sc.acceleration_limit[7:], [1, 2, 3, 4, 5, 6, 7])


@pytest.mark.parametrize(
    "extra",
    [
        "acceleration = { nope = 3.0 }\n",
        "acceleration = [1, 2]\n",
        "jerk = -1.0\n",
        "acceleration = { panda_joint1 = nan }\n",
    ],
)
def test_bad_overrides_are_refused(tmp_path, extra):
    with pytest.raises(SceneError):
        load_scene(_panda_toml(tmp_path, extra))


def _motion(scene) -> MotionLimits:
    vb = VelocityBounds(scene.lower, scene.upper, scene.velocity_limit, DT)
    return MotionLimits(vb, scene.acceleration_limit, scene.jerk_limit, DT)


def test_driving_into_a_position_limit_brakes_within_the_limits(panda_pair):
    """Full speed command towards the upper limits from mid-range, every step the box's
    top: position, velocity, acceleration and jerk limits all hold and the joints stop."""
    m = _motion(panda_pair)
    q = 0.5 * (panda_pair.lower + panda_pair.upper)
    qd, acc = np.zeros_like(q), np.zeros_like(q)
    lo, hi = np.empty_like(q), np.empty_like(q)
    for _ in range(3000):
        assert m(q, qd, acc, lo, hi) == 0
        new = hi.copy()
        assert m.broken(new, qd, acc) == ""
        acc = (new - qd) / DT
        qd = new
        q = q + DT * qd
        assert np.all(q <= panda_pair.upper + 1e-12)
        assert np.all(np.abs(qd) <= panda_pair.velocity_limit + 1e-12)
    assert np.all(np.abs(qd) < 1e-3)


def test_the_first_command_after_reset_starts_from_rest(panda_pair, close_q):
    ctrl = SelfCollisionController(panda_pair, [], native=False)
    big = np.array([[0.3, 0.0, 0.0], [-0.3, 0.0, 0.0]])
    r = ctrl.step(close_q, big)
    assert r.limits_relaxed == ""
    assert np.all(np.abs(r.qdot) <= panda_pair.acceleration_limit * DT * (1 + 1e-9))
    r2 = ctrl.step(close_q, big)
    assert np.any(np.abs(r2.qdot) > np.abs(r.qdot) + 1e-6)  # it keeps accelerating
    ctrl.reset()
    assert not ctrl.previous_command[0].any()
    r3 = ctrl.step(close_q, big)
    np.testing.assert_allclose(r3.qdot, r.qdot, atol=1e-7)
    start = np.full(panda_pair.n_active, 0.2)
    ctrl.reset(start)
    r4 = ctrl.step(close_q, np.zeros((2, 3)))
    assert np.all(np.abs(r4.qdot - start) <= panda_pair.acceleration_limit * DT * (1 + 1e-9))
    # a measured q̇ is the starting point instead of the last command
    r5 = ctrl.step(close_q, np.zeros((2, 3)), qdot_measured=np.zeros(panda_pair.n_active))
    assert np.all(np.abs(r5.qdot) <= panda_pair.acceleration_limit * DT * (1 + 1e-9))
    with pytest.raises(ControllerError):
        ctrl.reset(np.zeros(3))


def test_limits_off_is_the_velocity_box(panda_pair, close_q):
    ctrl = SelfCollisionController(panda_pair, [], native=False, limits=False)
    r = ctrl.step(close_q, np.array([[0.3, 0.0, 0.0], [-0.3, 0.0, 0.0]]))
    assert r.limits_relaxed == ""
    assert np.max(np.abs(r.qdot)) > 10 * panda_pair.acceleration_limit.max() * DT


def test_too_small_an_activation_for_the_approach_speed_is_refused(panda_pair):
    nf = NearField(panda_pair, activation=0.03)
    ctrl = SelfCollisionController(panda_pair, [], near_field=nf)
    assert 0 < ctrl.brake_speed < 0.5
    with pytest.raises(ControllerError, match="activation"):
        SelfCollisionController(panda_pair, [], near_field=nf, approach_speed=0.5)


def _within_limits(scene, qdots: np.ndarray) -> None:
    """Every command of a run from rest (the first included) within the velocity,
    acceleration and jerk limits (to round-off)."""
    v = np.vstack([np.zeros(scene.n_active), qdots])
    acc = np.diff(v, axis=0) / DT
    jerk = np.diff(np.vstack([np.zeros(scene.n_active), acc]), axis=0) / DT
    assert np.all(np.abs(qdots) <= scene.velocity_limit * (1 + 1e-9))
    assert np.all(np.abs(acc) <= scene.acceleration_limit * (1 + 1e-6) + 1e-6)
    assert np.all(np.abs(jerk) <= scene.jerk_limit * (1 + 1e-6) + 1e-3)


#: velocity box of the invariant test (a fraction of the URDF limits) and the fastest
#: approach its near field's activation must brake (the activation is derived from it)
SCALE, APPROACH = 0.3, 0.6
#: discrete-time deficit [m] allowed below min(d(0), m): dt·‖q̇‖²·L/(2k) with ‖q̇‖ ≤ 1.6 rad/s
#: in this box and L ≈ 2 m/rad² a bound on ‖∇²d‖ along the paths (barrier.py), plus the
#: near field's GJK tolerance
INVARIANT_TOL = 5e-4


@pytest.fixture(scope="module")
def invariant_ctrl(panda_pair):
    from multiarm_sca.runtime.controller import ACTIVATION_BUFFER, brake_speed

    probe = SelfCollisionController(panda_pair, [], native=False, velocity_scale=SCALE)
    assert probe.motion is not None
    margin = probe.settings.margin
    activation = margin + ACTIVATION_BUFFER + APPROACH / brake_speed(1.0, probe.motion, 0.5)
    nf = NearField(panda_pair, activation=round(activation + 0.005, 3))
    return SelfCollisionController(
        panda_pair, [], near_field=nf, velocity_scale=SCALE, twist=True, approach_speed=APPROACH
    )


@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    seed=st.integers(0, 2**31 - 1),
    scale=st.sampled_from([0.05, 0.5, 5.0, 1e3]),
)
def test_invariant_and_limits_under_random_commands(
    panda_pair, close_q, invariant_ctrl, seed, scale
):
    """Random twists within and far beyond the limits, driving the hands at each other: no
    step leaves d ≥ min(d(0), m) − tol, and no command breaks a velocity, acceleration or
    jerk limit (from rest after reset(), the first command included)."""
    ctrl = invariant_ctrl
    ctrl.reset()
    rng = np.random.default_rng(seed)
    kin = panda_pair.kinematics()
    q = close_q.copy()
    m = ctrl.settings.margin
    d0 = None
    qdots, clear = [], []
    for _ in range(250):
        kin.update(q)
        X = kin.task_positions()
        u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
        x = scale * rng.normal(size=(2, 6))
        x[0, :3] += scale * u
        x[1, :3] -= scale * u
        r = ctrl.step(q, x)
        assert r.status == "solved", r.solver
        assert r.limits_relaxed == ""
        d0 = r.clearance if d0 is None else d0
        clear.append(r.clearance)
        qdots.append(r.qdot)
        q = np.clip(q + DT * r.qdot, panda_pair.lower, panda_pair.upper)
    _within_limits(panda_pair, np.array(qdots))
    assert min(clear) >= min(d0, m) - INVARIANT_TOL


@pytest.mark.parametrize("native", [False, None])
def test_penetration_is_left_within_a_second_with_the_limits(panda_pair, close_q, native):
    """From configurations in contact (driven there without any barrier), a zero command
    with the near field and the limits frees the arms within 1 s; a step that breaks a limit
    to do it says so."""
    from multiarm_sca.sim.ground_truth import GroundTruth

    gt = GroundTruth(panda_pair)
    free = SelfCollisionController(panda_pair, [], native=False, limits=False)
    kin = panda_pair.kinematics()
    kin.update(close_q)
    X = kin.task_positions()
    u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
    xdot = np.stack([0.2 * u, -0.2 * u])
    q, inside = close_q.copy(), []
    for _ in range(1500):
        q = np.clip(q + DT * free.step(q, xdot).qdot, panda_pair.lower, panda_pair.upper)
        if gt.collided(q):
            inside.append(q.copy())
    assert len(inside) >= 20
    starts = inside[:: max(1, len(inside) // 4)][:4]
    for start in starts:
        ctrl = SelfCollisionController(
            panda_pair, [], near_field=NearField(panda_pair), native=native
        )
        q, prev, acc = start.copy(), np.zeros(panda_pair.n_active), np.zeros(panda_pair.n_active)
        for _ in range(500):
            r = ctrl.step(q, np.zeros((2, 3)))
            assert r.status != "zero"
            # safety first: where the rows and the limits conflict the limits give way, and
            # the result says so (never a silent break)
            broken = ctrl.motion.broken(r.qdot, prev, acc)
            assert broken == r.limits_relaxed
            acc, prev = (r.qdot - prev) / DT, r.qdot
            q = np.clip(q + DT * r.qdot, panda_pair.lower, panda_pair.upper)
        assert not gt.collided(q)


def _native_or_skip():
    from multiarm_sca.runtime.native_step import step_available

    if not step_available():
        pytest.skip("the extension is not built with the control step")


def test_compiled_step_agrees_with_the_python_step(panda_pair, close_q):
    """The compiled step with the limits (its own box from the shared previous command, the
    braked Γ rows) gives the Python step's commands, and the same Γ bounds, along a run from
    rest that drives the hands into each other and back (box edges active)."""
    from _runtime_helpers import synthetic_model_file
    from multiarm_sca.runtime import GammaModel

    _native_or_skip()
    mf = synthetic_model_file(panda_pair, np.random.default_rng(3), n_sv=200, bias=2.0)
    model = GammaModel.from_model_file(panda_pair, mf)
    ctrls = [
        SelfCollisionController(panda_pair, [model], native=native, precision="float64")
        for native in (True, False)
    ]
    assert ctrls[0].compiled and not ctrls[1].compiled
    kin = panda_pair.kinematics()
    q = close_q.copy()
    edges = 0
    for k in range(400):
        kin.update(q)
        X = kin.task_positions()
        u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
        xdot = np.stack([0.4 * u, -0.4 * u]) * (1 if k < 300 else -1)
        rc, rp = (c.step(q, xdot) for c in ctrls)
        assert rc.status == rp.status == "solved"
        assert rc.limits_relaxed == rp.limits_relaxed == ""
        np.testing.assert_allclose(rc.qdot, rp.qdot, atol=1e-6)
        np.testing.assert_allclose(ctrls[0]._qp.u, ctrls[1]._qp.u, rtol=1e-9, atol=1e-12)
        c = ctrls[1]
        edges += int(np.sum(np.minimum(rp.qdot - c._lo, c._hi - rp.qdot) < 1e-9))
        q = np.clip(q + DT * rp.qdot, panda_pair.lower, panda_pair.upper)
    assert edges > 100  # the acceleration and jerk bounds were active


def test_compiled_near_field_rows_and_box_agree_with_python(panda_pair, close_q):
    """Inside the compiled step, the limited box and the braked near-field rows are those of
    MotionLimits and fill_clearance_rows on the same state (the near field's own distances),
    and the near field's compiled fill_rows writes them too."""
    from multiarm_sca.runtime.qp import ControlQP, fill_clearance_rows

    _native_or_skip()
    nf = NearField(panda_pair, fade=0.0)  # the rows as the barrier writes them, unfaded
    ctrl = SelfCollisionController(panda_pair, [], near_field=nf, native=True)
    assert ctrl.compiled
    motion, n = ctrl.motion, panda_pair.n_active
    kin = panda_pair.kinematics()
    q = close_q.copy()
    lo, hi, blo, bhi = (np.empty(n) for _ in range(4))
    checked = 0
    for _ in range(1200):
        kin.update(q)
        X = kin.task_positions()
        u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
        prev, acc = ctrl.previous_command
        r = ctrl.step(q, np.stack([0.1 * u, -0.1 * u]))
        assert r.status == "solved" and "without" not in r.solver  # (no relaxed re-solve)
        motion(q, prev, acc, lo, hi)
        np.testing.assert_allclose(ctrl._lo, lo, atol=1e-12)
        np.testing.assert_allclose(ctrl._hi, hi, atol=1e-12)
        st = nf.state
        if st.count:
            motion.position_box(q, blo, bhi)
            rows = ctrl._near_rows
            ref = ControlQP.allocate(n, 0, 0, rows.stop)
            args = (ctrl._accel, (blo, bhi))
            margins = ctrl._pair_margin
            fill_clearance_rows(
                st.distance[: st.count], st.grad[: st.count], margins[st.arm_pair[: st.count]],
                lo, hi, ctrl.barrier, ref, rows, *args,
            )  # fmt: skip
            np.testing.assert_allclose(ctrl._qp.u[rows], ref.u[rows], rtol=1e-9, atol=1e-12)
            again = ControlQP.allocate(n, 0, 0, rows.stop)
            nf.fill_rows(again, rows, lo, hi, margins, ctrl.barrier, *args)
            np.testing.assert_allclose(again.u[rows], ref.u[rows], rtol=1e-9, atol=1e-12)
            checked += 1
        q = np.clip(q + DT * r.qdot, panda_pair.lower, panda_pair.upper)
    assert checked > 20


def test_committed_limits_vectors_are_the_python_truth(panda_pair):
    """cpp/tests/vectors/step/limits.npz (the C++ test's reference) is what the Python step
    with the limits computes now, up to its first relaxed step."""
    import _step_vectors

    folder = Path(__file__).parent.parent / "cpp" / "tests" / "vectors"
    v = np.load(folder / "step" / "limits.npz")
    gm = _step_vectors.models(panda_pair, folder)
    now = _step_vectors.limited_step_vectors(
        panda_pair, gm, np.random.default_rng(_step_vectors.SEED + 1)
    )
    stop = int(np.flatnonzero(v["keep"] == 0)[0]) if (v["keep"] == 0).any() else len(v["keep"])
    assert stop >= 20
    for key in ("q", "qdot", "qdot_prev", "acc_prev", "u"):
        tol = 1e-8 / DT if key == "acc_prev" else 1e-8  # (Δq̇/dt)
        np.testing.assert_allclose(now[key][:stop], v[key][:stop], rtol=0, atol=tol, err_msg=key)
    for key in ("acceleration", "jerk", "dt", "brake"):
        np.testing.assert_array_equal(now[key], v[key])


def test_braked_bounds_of_the_rows():
    """The rows' bounds with the acceleration limits: above the level the rate is also
    bounded by √(2β·a_h·(h − h*)); the cap is min(η·max(ḣ_B, 0), ḣ_max) of the limited box,
    with ḣ_max of a clearance row at least −√(2·a_h·(d − m/2)) (full deceleration stops at half
    the margin)."""
    from multiarm_sca.runtime.barrier import BarrierSettings

    bs = BarrierSettings(k=10.0, push_fraction=0.5, brake=0.5)
    g = np.array([[0.5, -0.2, 0.1]])
    accel = np.array([10.0, 5.0, 20.0])
    a_h = float(np.abs(g[0]) @ accel)  # 7 m/s²
    wide = (np.full(3, -1.0), np.full(3, 1.0))
    # far above the margin: the square root binds (k·(d − m) = 10 m/s)
    b = bs.clearance_bounds(np.array([1.01]), np.array([0.01]), g, *wide, accel, wide)
    assert b[0] == pytest.approx(math.sqrt(2 * 0.5 * a_h * 1.0))
    # near it, k·(d − m)
    b = bs.clearance_bounds(np.array([0.02]), np.array([0.01]), g, *wide, accel, wide)
    assert b[0] == pytest.approx(0.1)
    # below it, from a box that cannot reach η of B's best rate: the limited box's best
    lo, hi = np.full(3, -0.01), np.full(3, 0.01)
    best = float(np.where(g[0] > 0, hi, lo) @ g[0])
    b = bs.clearance_bounds(np.array([0.0]), np.array([0.01]), g, lo, hi, accel, wide)
    assert b[0] == pytest.approx(-best)
    # a box that only allows approach (moving fast towards): brake as hard as it allows
    lo, hi = np.array([-0.9, 0.5, -0.9]), np.array([-0.8, 0.6, -0.8])
    best = float(np.where(g[0] > 0, hi, lo) @ g[0])
    assert best < 0
    # far enough to stop at the floor (half the margin) at full deceleration: feasible at the
    # box's corner, −∇dᵀq̇ ≤ −ḋ_max
    assert math.sqrt(2 * a_h * (0.05 - 0.005)) > -best
    b = bs.clearance_bounds(np.array([0.05]), np.array([0.01]), g, lo, hi, accel, wide)
    assert b[0] == pytest.approx(-best)
    # too close for that: the approach allowed is the speed that stops at the floor, more
    # than the limited box can brake (the step then relaxes the limits: safety first)
    v_safe = math.sqrt(2 * a_h * (0.015 - 0.005))
    assert v_safe < -best
    b = bs.clearance_bounds(np.array([0.015]), np.array([0.01]), g, lo, hi, accel, wide)
    assert b[0] == pytest.approx(v_safe)
    # the Γ bound: the same rules about Γ = 2
    gg = g[0] * 10
    assert bs.bound(50.0, gg, *wide, accel, wide) == pytest.approx(
        min(10 * math.log(49.0), math.sqrt(2 * 0.5 * 10 * a_h * 48.0))
    )
    # without accel: the velocity box's bound, unchanged
    assert bs.bound(1.5, gg, *wide) == pytest.approx(
        max(bs.log_bound(1.5), -0.5 * BarrierSettings.best_rate(gg, *wide))
    )


@pytest.fixture(scope="module")
def bump_setup(panda_pair, close_q):
    """A Γ bump (Γ 3 far, 0.5 at its centre) on the path of an unconstrained approach from
    the close-work start, and that start."""
    from _runtime_helpers import bump_model

    free = SelfCollisionController(panda_pair, [], native=False, limits=False)
    kin = panda_pair.kinematics()
    kin.update(close_q)
    X = kin.task_positions()
    u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
    q, path = close_q.copy(), [close_q.copy()]
    for _ in range(150):
        q = np.clip(q + DT * free.step(q, np.stack([0.2 * u, -0.2 * u])).qdot,
                    panda_pair.lower, panda_pair.upper)  # fmt: skip
        path.append(q.copy())
    return bump_model(panda_pair, path[-1], close_q, gamma_far=3.0, gamma_center=0.5)


# derandomized: the last assertion (the commands reach half way to the level) depends on the
# seed's noise, and a seed drawn anew on each run let it fail by chance (seed 6439, scale 1)
@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.1, 1.0, 10.0, 1e3]))
def test_gamma_invariant_and_limits_under_random_commands(
    panda_pair, close_q, bump_setup, seed, scale
):
    """A Γ row always exists (no activation distance): with the braking bound, random
    commands towards the bump never take Γ below min(Γ(0), 2) − tol, and no command breaks a
    limit (from rest)."""
    ctrl = SelfCollisionController(panda_pair, [bump_setup], twist=True, precision="float64")
    rng = np.random.default_rng(seed)
    kin = panda_pair.kinematics()
    q = close_q.copy()
    gammas, qdots = [], []
    for _ in range(250):
        kin.update(q)
        X = kin.task_positions()
        u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
        x = scale * rng.normal(size=(2, 6))
        x[0, :3] += scale * u
        x[1, :3] -= scale * u
        r = ctrl.step(q, x)
        assert r.status == "solved" and r.limits_relaxed == "", r.solver
        gammas.append(float(r.gamma[0]))
        qdots.append(r.qdot)
        q = np.clip(q + DT * r.qdot, panda_pair.lower, panda_pair.upper)
    _within_limits(panda_pair, np.array(qdots))
    assert min(gammas) >= min(gammas[0], 2.0) - 1e-3
    # the commands drove the arms at least half way from Γ(0) to the level, where the row held
    assert min(gammas) < 0.5 * (gammas[0] + 2.0)
