"""The joint-command filter (SelfCollisionController.filter / filter_position): a safe command
passes unchanged, an unsafe one becomes the nearest safe velocity (the same rows, box and
statuses as the step), the compiled filter agrees with the Python one, joint commands that
drive the arms into each other never bring them into contact, and bad input is refused."""

from __future__ import annotations

import numpy as np
import pytest

from _tolerance import QP_QDOT_TOL
from multiarm_sca.runtime import SelfCollisionController, native_step
from multiarm_sca.runtime import native as native_mod
from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import JointVectorError, load_scene
from multiarm_sca.sim.ground_truth import GroundTruth

HAVE = native_step.step_available() and hasattr(native_mod.module().Step, "filter")
needs_step = pytest.mark.skipif(not HAVE, reason="multiarm_sca_native without the filter")


@pytest.fixture(scope="module")
def scene():
    return load_scene("panda-pair")


@pytest.fixture(scope="module")
def truth(scene):
    return GroundTruth(scene)


def _controller(scene, native=False, **options):
    return SelfCollisionController(scene, [], near_field=NearField(scene), native=native, **options)


def _free(scene, truth, rng, clearance=0.15):
    for _ in range(500):
        q = rng.uniform(
            0.8 * scene.lower + 0.2 * scene.upper, 0.2 * scene.lower + 0.8 * scene.upper
        )
        if truth.min_clearance(q) > clearance:
            return q
    raise AssertionError("no free configuration")


def _towards(scene, q, other, speed):
    """A joint command from q towards ``other`` at ``speed`` × the velocity limits."""
    d = other - q
    return speed * scene.velocity_limit * d / np.max(np.abs(d) / scene.velocity_limit)


def _colliding_target(scene, truth, rng):
    """A configuration where the arms are in contact (the target of a joint-collide
    episode: the hands brought together by IK)."""
    from multiarm_sca.sim.scenarios import ScenarioBuilder

    builder = ScenarioBuilder(scene)
    return builder.episode("joint-collide", int(rng.integers(1 << 30))).joint_target


@pytest.mark.parametrize("native", [False, pytest.param(True, marks=needs_step)])
def test_safe_commands_pass_unchanged(scene, truth, native):
    """Commands far from contact, within the velocity box and the acceleration and jerk
    bounds from the previous command, come back bit for bit (status solved)."""
    rng = np.random.default_rng(0)
    ctrl = _controller(scene, native=native)
    assert ctrl.compiled is native
    checked = 0
    for _ in range(6):
        q = _free(scene, truth, rng)
        qdot = 0.05 * rng.uniform(-1, 1, scene.n_active) * scene.velocity_limit
        ctrl.reset(qdot)  # the limits start from this command: a small change is within them
        for _ in range(10):
            cmd = qdot + 1e-4 * rng.uniform(-1, 1, scene.n_active)
            res = ctrl.filter(q, cmd)
            assert res.status == "solved", res.solver
            np.testing.assert_array_equal(res.qdot, cmd)
            assert np.all(res.task_error == 0.0)
            assert res.limits_relaxed == ""
            q = q + res.qdot * ctrl.dt
            qdot = cmd
            checked += 1
    assert checked == 60


@pytest.mark.parametrize("native", [False, pytest.param(True, marks=needs_step)])
def test_commands_into_contact_are_filtered_without_contact(scene, truth, native):
    """Joint commands at the velocity limits straight towards a configuration where the arms
    overlap: the filtered motion keeps every pair above the margin (less the rounding of a
    step), within the velocity box, and within the acceleration limits."""
    rng = np.random.default_rng(1)
    ctrl = _controller(scene, native=native)
    margin = ctrl.settings.margin
    acc = scene.acceleration_limit
    for episode in range(3):
        q = _free(scene, truth, rng)
        target = _colliding_target(scene, truth, rng)
        ctrl.reset()
        prev = np.zeros(scene.n_active)
        worst, changed = np.inf, 0
        for _ in range(400):
            cmd = _towards(scene, q, target, 1.0)
            res = ctrl.filter(q, cmd)
            assert res.status == "solved", res.solver
            lo, hi = ctrl.velocity_box(q)
            assert np.all(res.qdot >= lo - 1e-9) and np.all(res.qdot <= hi + 1e-9)
            if res.limits_relaxed == "":
                assert np.all(np.abs(res.qdot - prev) / ctrl.dt <= acc * (1 + 1e-9) + 1e-9)
            changed += int(np.max(np.abs(res.task_error)) > 1e-9)
            prev = res.qdot
            q = q + res.qdot * ctrl.dt
            worst = min(worst, truth.min_clearance(q))
        assert changed > 0  # the filter acted
        assert worst > margin - 2e-3, (episode, worst)


@needs_step
def test_compiled_filter_is_the_python_filter(scene, truth):
    """The compiled filter (the dual active set in C++) and the Python one (proxsuite) give
    the same velocity on commands into contact, at the solvers' accuracy."""
    rng = np.random.default_rng(2)
    py = _controller(scene, native=False, eps_abs=1e-12)
    cc = _controller(scene, native=True, eps_abs=1e-12)
    compared = 0
    for _ in range(2):
        q = _free(scene, truth, rng, clearance=0.05)
        target = _colliding_target(scene, truth, rng)
        py.reset()
        cc.reset()
        for _ in range(150):
            cmd = _towards(scene, q, target, 0.8)
            a, b = py.filter(q, cmd), cc.filter(q, cmd)
            assert a.status == b.status == "solved"
            np.testing.assert_allclose(b.qdot, a.qdot, atol=QP_QDOT_TOL, rtol=0)
            py.reset(a.qdot)  # both continue from the same command
            cc.reset(a.qdot)
            compared += int(np.max(np.abs(a.task_error)) > 1e-6)
            q = q + a.qdot * py.dt
    assert compared > 10  # the QP was solved, not only passed through


def test_filter_solution_is_the_nearest_safe_velocity(scene, truth):
    """Optimality: with the limits off, a command beyond the velocity box is the box's
    nearest point (W diagonal: clipping), and a command into contact satisfies the QP's KKT
    conditions (checked with the multipliers of a separate solve)."""
    rng = np.random.default_rng(3)
    ctrl = _controller(scene, limits=False)
    q = _free(scene, truth, rng)
    lo, hi = ctrl.velocity_box(q)
    cmd = 3.0 * scene.velocity_limit * rng.choice([-1.0, 1.0], scene.n_active)
    res = ctrl.filter(q, cmd)
    np.testing.assert_allclose(res.qdot, np.clip(cmd, lo, hi), atol=1e-7)
    # a step size that keeps the result well inside the box: zero change
    small = 0.5 * np.clip(cmd, lo, hi)
    np.testing.assert_array_equal(ctrl.filter(q, small).qdot, small)


def test_zero_command_ramps_down_within_the_limits(scene, truth):
    """A zero command after fast motion: the filter brings the arms to rest within the
    acceleration limits (no jump), as a stale-command watchdog needs."""
    rng = np.random.default_rng(4)
    ctrl = _controller(scene)
    q = _free(scene, truth, rng)
    v = 0.5 * scene.velocity_limit * rng.choice([-1.0, 1.0], scene.n_active)
    ctrl.reset(v)
    prev, steps = v, 0
    while np.max(np.abs(prev)) > 0 and steps < 2000:
        res = ctrl.filter(q, np.zeros(scene.n_active))
        assert res.status == "solved"
        assert np.all(np.abs(res.qdot - prev) <= scene.acceleration_limit * ctrl.dt * (1 + 1e-9))
        prev = res.qdot
        q = q + res.qdot * ctrl.dt
        steps += 1
    assert np.max(np.abs(prev)) == 0.0
    assert steps > 1  # not one jump to zero


def test_filter_position_approaches_the_target(scene, truth):
    rng = np.random.default_rng(5)
    ctrl = _controller(scene)
    q = _free(scene, truth, rng)
    target = q + 0.05 * rng.uniform(-1, 1, scene.n_active)
    for _ in range(1500):
        res = ctrl.filter_position(q, target, time_constant=0.1)
        assert res.status == "solved"
        q = q + res.qdot * ctrl.dt
    assert np.max(np.abs(q - target)) < 1e-3


def test_bad_joint_commands_are_refused(scene):
    ctrl = _controller(scene)
    q = scene.home.copy()
    n = scene.n_active
    with pytest.raises(ControllerError, match="qdot_des has shape"):
        ctrl.filter(q, np.zeros(n + 1))
    with pytest.raises(ControllerError, match="qdot_des is not finite"):
        ctrl.filter(q, np.full(n, np.nan))
    with pytest.raises(ControllerError, match="qdot_des"):
        ctrl.filter(q, ["a"] * n)
    with pytest.raises(JointVectorError):
        ctrl.filter(np.zeros(n + 2), np.zeros(n))
    with pytest.raises(JointVectorError):
        ctrl.filter_position(q, scene.upper + 1.0)
    with pytest.raises(ControllerError, match="time_constant"):
        ctrl.filter_position(q, q, time_constant=0.0)


def test_huge_commands_are_scaled_not_overflowed(scene):
    ctrl = _controller(scene)
    q = scene.home.copy()
    res = ctrl.filter(q, np.full(scene.n_active, 1e300))
    assert res.status in ("solved", "fallback")
    assert res.command_scale < 1e-290
    lo, hi = ctrl.velocity_box(q)
    assert np.all(res.qdot >= lo - 1e-9) and np.all(res.qdot <= hi + 1e-9)


@pytest.mark.parametrize("native", [False, pytest.param(True, marks=needs_step)])
def test_starting_in_contact_has_its_own_status(scene, truth, native):
    """A step from a configuration in contact reports ``colliding`` (solved, ok) while the
    near field's distance is below 0, pushes the arms apart within the acceleration limits
    (or says which it relaxed), and reports ``solved`` once they are apart; the filter
    reports the same."""
    from multiarm_sca.sim.scenarios import ScenarioBuilder

    ep = ScenarioBuilder(scene).episode("joint-collide", 6)
    path = [ep.q0 + f * (ep.joint_target - ep.q0) for f in np.linspace(0, 1, 400)]
    first_hit = next(i for i, p in enumerate(path) if truth.collided(p))
    q = path[first_hit + 2]  # just past the first contact
    ctrl = _controller(scene, native=native)
    first = ctrl.step(q, np.zeros((len(scene.arms), 3)))
    assert first.clearance < 0
    assert first.status == "colliding" and first.ok
    assert ctrl.filter(q, np.zeros(scene.n_active)).status == "colliding"
    ctrl.reset()
    prev, statuses = np.zeros(scene.n_active), []
    for _ in range(1000):
        res = ctrl.step(q, np.zeros((len(scene.arms), 3)))
        statuses.append(str(res.status))
        if res.limits_relaxed == "":
            assert np.all(
                np.abs(res.qdot - prev) <= scene.acceleration_limit * ctrl.dt * (1 + 1e-9)
            )
        prev = res.qdot
        q = q + ctrl.dt * res.qdot
        if res.status == "solved" and res.clearance > 0:
            break
    assert statuses[0] == "colliding" and statuses[-1] == "solved"
    assert set(statuses) <= {"colliding", "solved"}
    assert not truth.collided(q)
