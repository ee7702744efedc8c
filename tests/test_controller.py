"""Controller: QP matrices, KKT conditions of the returned solutions, constraints and bounds at
the solution, behaviour at Γ ≤ 1, fallback on an infeasible problem, input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _runtime_helpers import approach_velocity, bump_model, rollout
from _tolerance import assert_sums_close
from multiarm_sca.runtime import (
    BarrierSettings,
    ControllerError,
    GammaModel,
    SelfCollisionController,
    VelocityBounds,
    build_qp,
)
from multiarm_sca.scene import JointVectorError, load_scene

DT = 0.002


@pytest.fixture(scope="module")
def setup(panda_pair):
    """A bump model whose collided centre lies on the unconstrained approach trajectory."""
    xdot = approach_velocity(panda_pair)
    qs, _ = rollout(SelfCollisionController(panda_pair, []), panda_pair.home, xdot, 1500)
    model = bump_model(panda_pair, qs[-1], panda_pair.home)
    return {"xdot": xdot, "free_path": qs, "model": model, "centre": qs[-1]}


def kkt_residuals(qp, sol):
    """Stationarity, primal feasibility, dual sign and complementarity (proxsuite signs)."""
    x, y, z = sol.x, sol.y, sol.z
    z_in, z_box = z[: qp.n_in], z[qp.n_in :]
    stat = qp.H @ x + qp.g + qp.A.T @ y + qp.C.T @ z_in + z_box
    Cx = qp.C @ x
    up, down = z_box > 0, z_box < 0
    return {
        "stationarity": np.abs(stat).max(),
        "primal": qp.violation(x),
        "dual_sign": max(0.0, -z_in.min(initial=0.0)),  # l = −inf: only upper bounds
        "compl_in": np.abs(z_in * (Cx - qp.u)).max(initial=0.0),
        "compl_box": max(
            np.abs(z_box[up] * (x[up] - qp.u_box[up])).max(initial=0.0),
            np.abs(z_box[down] * (x[down] - qp.l_box[down])).max(initial=0.0),
        ),
    }


def test_barrier_bound_closed_form():
    b = BarrierSettings(k=10.0, delta=0.05, push_fraction=0.5)
    r = [b.log_bound(g) for g in (3.0, 2.0, 1.05, 1.0, 0.0)]
    expected = [10 * math.log(2), 0.0, 10 * math.log(0.05), 10 * (math.log(0.05) - 1), 0]
    expected[4] = 10 * (math.log(0.05) - 21)
    np.testing.assert_allclose(r, expected, atol=1e-12)
    # C¹ at the junction
    e = 1e-7
    slope = (b.log_bound(1.05 + e) - b.log_bound(1.05 - e)) / (2 * e)
    assert slope == pytest.approx(10 / 0.05, rel=1e-5)
    # cap: the demanded rate is at most η·Γ̇_max, Γ̇_max = Σ max(g l, g u)
    g = np.array([1.0, -2.0, 0.0])
    lo, hi = np.array([-1.0, -0.5, -1.0]), np.array([2.0, 1.0, 1.0])
    rate_max = 1.0 * 2.0 + 2.0 * 0.5
    assert b.bound(0.5, g, lo, hi) == pytest.approx(-0.5 * rate_max)
    assert b.bound(3.0, g, lo, hi) == pytest.approx(10 * math.log(2))
    # Γ̇_max is the largest ∇Γᵀq̇ over the box: its corners, for random gradients
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T
    for grad in np.random.default_rng(4).normal(size=(20, 3)):
        assert b.best_rate(grad, lo, hi) == pytest.approx(float((corners @ grad).max()))


def test_velocity_bounds_closed_form():
    vb = VelocityBounds(np.array([-1.0, -1.0]), np.array([1.0, 1.0]), np.array([2.0, 2.0]),
                        dt=0.01, margin=0.1, gain=0.5)  # fmt: skip
    lo, hi = np.empty(2), np.empty(2)
    vb(np.array([0.0, 0.97]), lo, hi)
    np.testing.assert_allclose(lo, [-2.0, -2.0])
    np.testing.assert_allclose(hi, [2.0, 20.0 * 0.03])  # κ = min(2/0.1, 0.5/0.01) = 20
    vb(np.array([-1.0, 1.0 + 1e-10]), lo, hi)  # at (or just past) the limits: no motion out
    assert lo[0] == 0.0 and hi[1] == 0.0 and hi[0] == 2.0 and lo[1] == -2.0
    vb2 = VelocityBounds(-np.ones(1), np.ones(1), np.array([100.0]), dt=0.01, gain=0.5)
    vb2(np.array([0.9]), lo[:1], hi[:1])
    assert 0.9 + 0.01 * hi[0] <= 1.0  # one step covers at most gain·(distance)


def test_qp_matrices(panda_pair, setup):
    ctrl = SelfCollisionController(
        panda_pair, [setup["model"]], weights=2e-3, rho=3.0, limits=False
    )
    q = setup["free_path"][900]
    qp = ctrl.build_qp(q, setup["xdot"])
    n, m = panda_pair.n_active, 6
    assert (qp.n, qp.n_eq, qp.n_in) == (n + m, m, 1)
    np.testing.assert_allclose(qp.H, np.diag(np.r_[np.full(n, 2e-3), np.full(m, 3.0)]))
    kin = panda_pair.kinematics()
    kin.update(q, jacobians=True)
    _, jt = kin.task_positions(), kin.task_jacobians()
    np.testing.assert_allclose(qp.A, np.hstack([jt.reshape(m, n), -np.eye(m)]), atol=1e-15)
    np.testing.assert_allclose(qp.b, setup["xdot"].ravel())
    gamma, grad = setup["model"].gamma_and_grad(q, ctrl.precision)  # as the controller
    lo, hi = ctrl.velocity_box(q)
    norm = np.linalg.norm(grad)
    np.testing.assert_allclose(qp.C[0], np.r_[-grad / norm, np.zeros(m)])
    expected_u = ctrl.barrier.bound(gamma, grad, lo, hi) / norm
    assert qp.u[0] == pytest.approx(expected_u)
    np.testing.assert_allclose(qp.l_box, np.r_[lo, np.full(m, -np.inf)])
    np.testing.assert_allclose(qp.u_box, np.r_[hi, np.full(m, np.inf)])
    # the module-level builder gives the same matrices
    qp2 = build_qp(jt.reshape(m, n), setup["xdot"].ravel(), np.array([gamma]), grad[None], lo,
                   hi, weights=2e-3, rho=3.0, barrier=ctrl.barrier)  # fmt: skip
    for name in ("H", "A", "b", "C", "u", "l_box", "u_box"):
        np.testing.assert_allclose(getattr(qp2, name), getattr(qp, name), atol=1e-15)
    # and step() refills its own QP in place to the same matrices: ∇Γ is a sum over the
    # features whose rounding depends on the BLAS path (alignment, SIMD width), so the rows
    # agree to the bound of that sum (tests/_tolerance.py), the rest exactly
    ctrl.step(q, setup["xdot"])
    n_terms = len(kin.features())
    for name in ("H", "A", "b", "C", "u", "l_box", "u_box"):
        got, want = getattr(ctrl._qp, name), getattr(qp, name)
        assert_sums_close(got, want, n_terms, what=name)


@pytest.mark.parametrize("where", [0, 900, 1200])
def test_kkt_and_constraints_at_the_solution(panda_pair, setup, where):
    """Far from (0), at (900: Γ≈1.5 without control) and inside the bump region (1200)."""
    ctrl = SelfCollisionController(panda_pair, [setup["model"]], keep_duals=True, limits=False)
    q = setup["free_path"][where]
    xdot = 5.0 * setup["xdot"]  # fast enough that velocity bounds become active
    res = ctrl.step(q, xdot)
    assert res.status == "solved"
    qp, sol = ctrl.build_qp(q, xdot), ctrl.last_solve
    kkt = kkt_residuals(qp, sol)
    scale = max(1.0, np.abs(qp.H @ sol.x).max())
    assert kkt["stationarity"] < 1e-7 * scale
    assert kkt["primal"] < 1e-8 and kkt["dual_sign"] < 1e-9
    assert kkt["compl_in"] < 1e-8 and kkt["compl_box"] < 1e-8
    # the returned velocity honours the box and the collision constraint
    lo, hi = ctrl.velocity_box(q)
    assert np.all(res.qdot >= lo) and np.all(res.qdot <= hi)
    gamma, grad = setup["model"].gamma_and_grad(q, ctrl.precision)
    bound = ctrl.barrier.bound(gamma, grad, lo, hi)
    assert -grad @ res.qdot <= bound + 1e-8
    np.testing.assert_allclose(res.task_error.ravel(), qp.A[:, :14] @ res.qdot - xdot.ravel(),
                               atol=1e-7)  # fmt: skip
    if where > 0:  # the collision constraint and some velocity bounds are active
        assert sol.z[0] > 1e-3 and np.sum(np.abs(sol.z[1:]) > 1e-9) >= 2
    if where == 1200:  # inside the learned collision region: Γ must increase
        assert gamma < 1 and grad @ res.qdot > 0
    if where == 0:  # nothing active: q̇ is damped least squares, (W + ρJᵀJ)⁻¹ρJᵀẋ
        J = qp.A[:, :14]
        dls = np.linalg.solve(1e-3 * np.eye(14) + J.T @ J, J.T @ setup["xdot"].ravel())
        res0 = ctrl.step(q, setup["xdot"])
        np.testing.assert_allclose(res0.qdot, dls, atol=1e-7)


def test_full_weight_matrix_uses_the_dense_hessian(panda_pair, setup):
    """A non-diagonal W (dense proxsuite Hessian) gives the KKT solution; a diagonal W the
    diagonal Hessian type, and a solver built for a diagonal H refuses any other."""
    from multiarm_sca.runtime import DenseQPSolver

    n = panda_pair.n_active
    L = np.tril(np.random.default_rng(4).normal(size=(n, n))) * 0.1 + np.eye(n)
    W = 1e-3 * (L @ L.T)
    ctrl = SelfCollisionController(
        panda_pair, [setup["model"]], weights=W, keep_duals=True, limits=False
    )
    assert not ctrl._solver.diagonal_hessian
    assert SelfCollisionController(panda_pair, [], weights=np.ones(n))._solver.diagonal_hessian
    q = setup["free_path"][900]
    res = ctrl.step(q, 5.0 * setup["xdot"])
    assert res.status == "solved"
    qp = ctrl.build_qp(q, 5.0 * setup["xdot"])
    kkt = kkt_residuals(qp, ctrl.last_solve)
    assert kkt["stationarity"] < 1e-7 and kkt["primal"] < 1e-8
    diagonal = DenseQPSolver(qp.n, qp.n_eq, qp.n_in, diagonal_hessian=True)
    refused = diagonal.solve(qp)
    assert not refused.found and "H is not diagonal" in refused.status


def test_controller_precision(panda_pair, setup):
    """float32 (default) and float64 controllers report the model's Γ in their precision and
    give nearly the same velocity; an unknown precision is refused."""
    model, q = setup["model"], setup["free_path"][900]
    r32 = SelfCollisionController(panda_pair, [model]).step(q, setup["xdot"])
    r64 = SelfCollisionController(panda_pair, [model], precision="float64").step(q, setup["xdot"])
    assert r32.gamma[0] == model.gamma(q, "float32") and r64.gamma[0] == model.gamma(q)
    assert r32.status == r64.status == "solved"
    np.testing.assert_allclose(r32.qdot, r64.qdot, atol=1e-4)
    with pytest.raises(ControllerError, match="precision must be one of"):
        SelfCollisionController(panda_pair, [model], precision="float16")


def test_collision_rows_need_the_box_rate_only_below_the_level(panda_pair, setup):
    """The QP's collision bound equals b(Γ) = max(r(Γ), −η·Γ̇_max) at every Γ, whether or not
    the rate Γ̇_max is computed (it is only where r(Γ) < 0, i.e. Γ < 2)."""
    from multiarm_sca.runtime.qp import ControlQP, fill_collision_rows

    n = panda_pair.n_active
    rng = np.random.default_rng(5)
    lo, hi = -rng.uniform(0.1, 2, n), rng.uniform(0.1, 2, n)
    grads = rng.normal(size=(4, n)) * 0.3
    gammas = np.array([0.4, 1.2, 2.0, 3.5])
    barrier = BarrierSettings(k=10.0, delta=0.05, push_fraction=0.5)
    qp = ControlQP.allocate(n, 0, 0, 4)
    fill_collision_rows(gammas, grads, lo, hi, barrier, qp)
    norms = np.linalg.norm(grads, axis=1)
    # b = max(r(Γ), −η·Γ̇_max), written out: r from the closed form, Γ̇_max from the corners
    r = np.where(
        gammas - 1 >= 0.05, 10 * np.log(np.maximum(gammas - 1, 1e-300)),
        10 * (math.log(0.05) + (gammas - 1 - 0.05) / 0.05),
    )  # fmt: skip
    rate = np.sum(np.maximum(grads * lo, grads * hi), axis=1)
    np.testing.assert_allclose(qp.u * norms, np.maximum(r, -0.5 * rate))
    np.testing.assert_allclose(qp.C, -grads / norms[:, None])
    assert qp.finite
    gammas[1] = np.nan
    fill_collision_rows(gammas, grads, lo, hi, barrier, qp)
    assert not qp.finite


def test_reset_gives_the_same_solution_from_scratch(panda_pair, setup):
    ctrl = SelfCollisionController(panda_pair, [setup["model"]])
    q = setup["free_path"][900]
    first = ctrl.step(q, setup["xdot"])
    ctrl.step(setup["free_path"][0], setup["xdot"])
    ctrl.reset()
    assert ctrl.last_solve is None
    again = ctrl.step(q, setup["xdot"])
    assert again.status == "solved"
    np.testing.assert_allclose(again.qdot, first.qdot, atol=1e-7)


def test_closed_loop_keeps_gamma_above_two(panda_pair, setup):
    """The invariant: Γ(t) ≥ min(Γ(0), 2) − ε. Without the model the same command reaches
    Γ = 0.5 (collided)."""
    model = setup["model"]
    free_gamma = model.gamma_batch(setup["free_path"])
    assert free_gamma[0] > 2.8 and free_gamma.min() < 0.6
    ctrl = SelfCollisionController(panda_pair, [model])
    qs, results = rollout(ctrl, panda_pair.home, setup["xdot"], 1500)
    gamma = model.gamma_batch(qs)
    assert all(r.status == "solved" for r in results)
    assert gamma.min() >= 2.0 - 1e-3
    assert gamma[-1] < 2.01  # the constraint was active: the arms stopped at the level
    # the reported Γ is the model's float32 evaluation at each q (the controller's default),
    # close to float64
    reported = np.array([r.gamma[0] for r in results])
    np.testing.assert_array_equal(
        reported[::100], [model.gamma(q, precision="float32") for q in qs[:-1:100]]
    )
    np.testing.assert_allclose(reported, gamma[:-1], atol=1e-4)


def test_below_the_level_gamma_never_decreases_and_leaves_collision(panda_pair, setup):
    model = setup["model"]
    ctrl = SelfCollisionController(panda_pair, [model])
    start = setup["centre"] + 1e-3  # Γ ≈ 0.5, inside the learned collision region
    qs, results = rollout(ctrl, start, np.zeros((2, 3)), 400)
    gamma = model.gamma_batch(qs)
    assert gamma[0] < 0.55
    assert all(r.status == "solved" for r in results)
    assert np.diff(gamma).min() > -1e-9  # non-decreasing below Γ = 2
    assert gamma[200] > 1.0 and gamma[-1] > 1.9  # pushed out, then towards the level


def test_exact_centre_with_zero_gradient_is_handled(panda_pair, setup):
    ctrl = SelfCollisionController(panda_pair, [setup["model"]])
    res = ctrl.step(setup["centre"], np.zeros((2, 3)))
    assert res.status == "solved" and np.all(np.isfinite(res.qdot))


def test_infeasible_problem_falls_back(panda_pair, setup, monkeypatch):
    """Two models with opposite gradients, both below the level: no velocity increases both."""
    m1 = setup["model"]
    mf = m1.model_file
    m2 = GammaModel.from_arrays(  # Γ₂ = 3 − Γ₁ (mirror): ∇Γ₂ = −∇Γ₁
        panda_pair, mf.support_vectors, -mf.coef, mf.rbf_gamma, bias=1.0 - mf.bias
    )
    q = setup["free_path"][1000]
    g1, g2 = m1.gamma(q), m2.gamma(q)
    assert 1 < g1 < 2 and 1 < g2 < 2 and g1 + g2 == pytest.approx(3.0)
    ctrl = SelfCollisionController(panda_pair, [m1, m2], keep_duals=True, limits=False)
    res = ctrl.step(q, setup["xdot"])
    assert res.status == "fallback" and not res.ok
    assert "fallback PROXQP_SOLVED" in res.solver
    lo, hi = ctrl.velocity_box(q)
    assert np.all(res.qdot >= lo) and np.all(res.qdot <= hi)
    # the fallback QP is solved to KKT and is least violating: with opposite (normalised)
    # rows the optimum splits the violation equally between the two constraints
    fb = ctrl.build_fallback_qp(q)
    sol = ctrl._fallback_solver.solve(fb)
    kkt = kkt_residuals(fb, sol)
    assert kkt["stationarity"] < 1e-6 and kkt["primal"] < 1e-8
    qp = ctrl.build_qp(q, setup["xdot"])
    violation = qp.C[:, :14] @ res.qdot - qp.u
    assert violation.min() > 0
    assert violation[0] == pytest.approx(violation[1], rel=1e-4)
    # if the fallback fails too, the step returns zero velocity, flagged
    fail = ctrl._fallback_solver.solve(fb)
    fail.found = False
    monkeypatch.setattr(ctrl._fallback_solver, "solve", lambda qp: fail)
    res = ctrl.step(q, setup["xdot"])
    assert res.status == "zero" and np.all(res.qdot == 0.0)


def test_bounds_honoured_at_joint_limits(panda_pair):
    ctrl = SelfCollisionController(panda_pair, [])
    q = panda_pair.upper.copy()  # every joint at its upper limit
    xdot = np.array([[1.0, 1.0, 1.0], [-1.0, 1.0, -1.0]])
    res = ctrl.step(q, xdot)
    assert res.status == "solved"
    assert np.all(res.qdot <= 0.0)
    assert np.all(q + DT * res.qdot <= panda_pair.upper)
    qs, results = rollout(ctrl, panda_pair.home, 10 * xdot, 500)
    assert np.all(qs >= panda_pair.lower) and np.all(qs <= panda_pair.upper)
    assert all(np.all(np.abs(r.qdot) <= panda_pair.velocity_limit + 1e-12) for r in results)


def test_twist_tracking(panda_pair):
    ctrl = SelfCollisionController(panda_pair, [], twist=True, weights=1e-8, limits=False)
    xdot = np.array([[0.01, 0, 0, 0, 0, 0.02], [0, 0.01, 0, 0.02, 0, 0]])
    q = panda_pair.home + 0.1
    res = ctrl.step(q, xdot)
    kin = panda_pair.kinematics()
    kin.update(q, jacobians=True)
    jt = kin.task_jacobians(twist=True)
    np.testing.assert_allclose(jt.reshape(12, 14) @ res.qdot, xdot.ravel(), atol=1e-6)
    with pytest.raises(ControllerError, match=r"expected \(2, 6\)"):
        ctrl.step(q, xdot[:, :3])


def test_inputs_are_checked(panda_pair, setup):
    ctrl = SelfCollisionController(panda_pair, [setup["model"]])
    q = panda_pair.home.copy()
    q[2] = np.nan
    with pytest.raises(JointVectorError, match="not finite"):
        ctrl.step(q, setup["xdot"])
    q = panda_pair.home.copy()
    q[5] = panda_pair.lower[5] - 0.01  # a measured q beyond the tolerance: stop, no exception
    res = ctrl.step(q, setup["xdot"])
    assert res.status == "zero" and np.all(res.qdot == 0.0)
    with pytest.raises(JointVectorError, match="shape"):
        ctrl.step(q[:7], setup["xdot"])
    with pytest.raises(ControllerError, match="not finite"):
        ctrl.step(panda_pair.home, np.full((2, 3), np.inf))
    with pytest.raises(ControllerError, match=r"k·dt = 2 must be < 1"):
        SelfCollisionController(panda_pair, [], dt=0.2, k=10.0)
    with pytest.raises(ControllerError, match="not a GammaModel"):
        SelfCollisionController(panda_pair, ["model.npz"])  # type: ignore[list-item]
    with pytest.raises(ControllerError, match="positive definite"):
        SelfCollisionController(panda_pair, [], weights=-1.0)
    baxter = load_scene("baxter")
    with pytest.raises(ControllerError, match="belongs to scene 'panda-pair'"):
        SelfCollisionController(baxter, [setup["model"]])


def test_non_finite_gamma_stops_the_arms(panda_pair, setup, monkeypatch):
    model = setup["model"]
    ctrl = SelfCollisionController(panda_pair, [model], native=False)  # (patched: Python)

    def broken(phi, jac, out=None, precision=None):
        out[:] = np.nan
        return np.nan, out

    monkeypatch.setattr(ctrl.models[0], "gamma_and_grad_from_features", broken)  # its copy
    res = ctrl.step(panda_pair.home, setup["xdot"])
    assert res.status == "zero" and res.solver == "non-finite Γ"
    assert np.all(res.qdot == 0.0) and np.isnan(res.gamma[0])
