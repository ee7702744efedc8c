"""The controller cannot be knocked out of real time: huge commands are scaled before the QP
and no input leaves the solver in a bad state; controllers that share a model in two threads
stay correct; a measured q a little past a limit is clamped, further out the arms stop."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from _runtime_helpers import synthetic_model_file
from multiarm_sca.runtime import ControllerError, GammaModel, SelfCollisionController
from multiarm_sca.scene import JointVectorError
from multiarm_sca.scene.joints import MEASURED_Q_TOLERANCE as Q_TOLERANCE

NORMAL = np.array([[0.05, 0.0, 0.02], [-0.05, 0.01, 0.0]])


@pytest.fixture(scope="module")
def model(panda_pair):
    mf = synthetic_model_file(panda_pair, np.random.default_rng(3), n_sv=200)
    return GammaModel.from_model_file(panda_pair, mf)


def _fresh(panda_pair, model, **kw) -> SelfCollisionController:
    # no acceleration limits: the steps after a bad input are compared with a fresh
    # controller's, which has no previous command
    return SelfCollisionController(panda_pair, [model], **{"limits": False, **kw})


@pytest.mark.parametrize("bad", [1e300, 1e6, 1e3, -1e300])
def test_a_huge_command_is_scaled_and_later_steps_are_normal(panda_pair, model, bad):
    q = panda_pair.home
    ctrl = _fresh(panda_pair, model)
    ctrl.step(q, NORMAL)
    huge = np.full((2, 3), bad)
    res = ctrl.step(q, huge)
    assert res.status == "solved", res.solver
    speed = np.sqrt(3.0) * abs(bad)  # every arm: (bad, bad, bad)
    assert res.command_scale == pytest.approx(ctrl.max_task_speed / speed)
    assert np.all(np.isfinite(res.qdot))
    later = [ctrl.step(q, NORMAL) for _ in range(20)]
    assert all(r.status == "solved" for r in later)
    assert all(r.command_scale == 1.0 for r in later)
    # the step after the huge one is the step of a controller that never saw it (to the
    # solver's tolerance: the warm starts differ)
    ref = _fresh(panda_pair, model)
    ref.step(q, NORMAL)
    np.testing.assert_allclose(later[0].qdot, ref.step(q, NORMAL).qdot, atol=1e-6)


def test_a_scaled_command_keeps_its_direction(panda_pair, model):
    ctrl = _fresh(panda_pair, model)
    x = np.array([[30.0, 0.0, 0.0], [0.0, -40.0, 0.0]])
    res = ctrl.step(panda_pair.home, x)
    assert res.command_scale == pytest.approx(ctrl.max_task_speed / 40.0)
    ref = _fresh(panda_pair, model).step(panda_pair.home, x * res.command_scale)
    np.testing.assert_allclose(res.qdot, ref.qdot, atol=1e-12)


def test_twists_scale_linear_and_angular_parts(panda_pair, model):
    ctrl = _fresh(panda_pair, model, twist=True)
    x = np.zeros((2, 6))
    x[0, 3] = 10 * ctrl.max_task_rate  # angular part 10× the bound
    res = ctrl.step(panda_pair.home, x)
    assert res.command_scale == pytest.approx(0.1)
    assert res.status == "solved"


def test_reset_starts_from_a_new_solver(panda_pair, model):
    """After a solve that failed, reset() gives exactly a new controller's first step (the
    Python solver; tests/test_native_step.py has the compiled one)."""
    q = panda_pair.home
    ctrl = _fresh(panda_pair, model, native=False)
    ctrl.step(q, NORMAL)
    solver = ctrl._solver
    old = solver._qp
    ctrl.reset()
    assert solver._qp is not old  # a new proxsuite object: no warm start, no adapted penalties
    first = ctrl.step(q, NORMAL)
    fresh = _fresh(panda_pair, model, native=False)
    np.testing.assert_array_equal(first.qdot, fresh.step(q, NORMAL).qdot)


def test_a_refused_solution_is_not_warm_started_from(panda_pair, model):
    from multiarm_sca.runtime.solver import DenseQPSolver

    ctrl = _fresh(panda_pair, model)
    ctrl.step(panda_pair.home, NORMAL)
    qp = ctrl.build_qp(panda_pair.home, NORMAL)
    solver = DenseQPSolver(qp.n, qp.n_eq, qp.n_in, diagonal_hessian=True, keep_duals=False)
    qp.b[:] = 1e300  # diverges (the controller never passes this: it scales first)
    bad = solver.solve(qp)
    assert not bad.found
    good = ctrl.build_qp(panda_pair.home, NORMAL)
    res = solver.solve(good)
    assert res.found
    np.testing.assert_array_equal(
        res.x,
        DenseQPSolver(qp.n, qp.n_eq, qp.n_in, diagonal_hessian=True, keep_duals=False)
        .solve(good)
        .x,
    )


def test_controllers_sharing_a_model_in_two_threads_are_correct(panda_pair, model):
    """Γ of every step equals a single-threaded run exactly (a shared buffer corrupted it);
    solved velocities agree to the solver's tolerance (the QP solution is reproducible only to
    rounding: its vectorised sums depend on the buffers' alignment)."""
    rng = np.random.default_rng(7)
    home, lo, hi = panda_pair.home, panda_pair.lower, panda_pair.upper
    qs = [np.clip(home + rng.uniform(-0.3, 0.3, size=(600, len(home))), lo, hi) for _ in "ab"]

    def run(ctrl, Q, out):
        for q in Q:
            r = ctrl.step(q, NORMAL)
            out.append((r.gamma.copy(), r.qdot.copy(), r.status))

    expected = []
    for Q in qs:
        exp: list = []
        run(_fresh(panda_pair, model), Q, exp)
        expected.append(exp)
    got: list[list] = [[], []]
    ctrls = [_fresh(panda_pair, model) for _ in range(2)]
    threads = [
        threading.Thread(target=run, args=(c, Q, o)) for c, Q, o in zip(ctrls, qs, got, strict=True)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    n_solved = 0
    for exp, g in zip(expected, got, strict=True):
        assert len(g) == len(exp)
        for (ge, qe, se), (gg, qg, sg) in zip(exp, g, strict=True):
            np.testing.assert_array_equal(gg, ge)
            if se == sg == "solved":
                n_solved += 1
                np.testing.assert_allclose(qg, qe, rtol=0, atol=1e-5)
    assert n_solved > 1100


def test_the_models_copy_shares_arrays_not_buffers(panda_pair, model):
    c = model.copy()
    assert c._T64 is model._T64 and c._w is not model._w and c.input is not model.input
    q = panda_pair.home
    assert c.gamma(q) == model.gamma(q)


@pytest.mark.parametrize("excess", [5e-9, 1e-4, 0.9 * Q_TOLERANCE])
@pytest.mark.parametrize("side", ["lower", "upper"])
def test_q_slightly_past_a_limit_is_clamped_and_reported(panda_pair, model, excess, side):
    ctrl = _fresh(panda_pair, model)
    q = panda_pair.home.copy()
    j = 3
    q[j] = panda_pair.lower[j] - excess if side == "lower" else panda_pair.upper[j] + excess
    res = ctrl.step(q, NORMAL)
    assert res.status == "solved"
    assert res.q_clamped == pytest.approx(excess, rel=1e-6, abs=1e-15)
    clamped = q.copy()
    clamped[j] = panda_pair.lower[j] if side == "lower" else panda_pair.upper[j]
    ref = _fresh(panda_pair, model).step(clamped, NORMAL)
    np.testing.assert_array_equal(res.qdot, ref.qdot)
    # the velocity does not push further out
    assert (res.qdot[j] >= 0) if side == "lower" else (res.qdot[j] <= 0)
    assert _fresh(panda_pair, model).step(panda_pair.home, NORMAL).q_clamped == 0.0


def test_q_beyond_the_tolerance_stops_the_arms(panda_pair, model):
    ctrl = _fresh(panda_pair, model)
    q = panda_pair.home.copy()
    q[5] = panda_pair.upper[5] + 2 * Q_TOLERANCE
    res = ctrl.step(q, NORMAL)
    assert res.status == "zero" and not res.ok
    assert np.array_equal(res.qdot, np.zeros(panda_pair.n_active))
    assert "beyond the limit tolerance" in res.solver and res.q_clamped == pytest.approx(
        2 * Q_TOLERANCE
    )
    assert ctrl.step(panda_pair.home, NORMAL).status == "solved"


def test_non_finite_and_misshapen_inputs_still_raise(panda_pair, model):
    ctrl = _fresh(panda_pair, model)
    q = panda_pair.home.copy()
    q[2] = np.nan
    with pytest.raises(JointVectorError, match="not finite"):
        ctrl.step(q, NORMAL)
    q[2] = np.inf
    with pytest.raises(JointVectorError, match="not finite"):
        ctrl.step(q, NORMAL)
    with pytest.raises(JointVectorError, match="shape"):
        ctrl.step(panda_pair.home[:7], NORMAL)
    with pytest.raises(ControllerError, match="not finite"):
        ctrl.step(panda_pair.home, np.full((2, 3), np.nan))
    with pytest.raises(ControllerError, match="shape"):
        ctrl.step(panda_pair.home, np.zeros(6))
    assert ctrl.step(panda_pair.home, NORMAL).status == "solved"
