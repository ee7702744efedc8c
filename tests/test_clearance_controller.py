"""Clearance barrier in the controller: rows −∇dᵀq̇ ≤ k·(d − m) from clearance sources and the
exact near field; the invariant d ≥ min(d(0), m) against the exact mesh distance, the push-out
below the margin, per-pair margins, mixes with a Γ model, the QP rows, bad settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _runtime_helpers import bump_model, rollout
from multiarm_sca.runtime import ControllerError, SelfCollisionController
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.sim.ground_truth import GroundTruth
from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

STEPS = 800


class HandDistance:
    """An analytic clearance source: distance between the two task-frame origins minus
    ``radius`` [m], with its exact gradient (stands for a learned clearance model)."""

    def __init__(self, scene, radius: float, arms=("left", "right")):
        self.kin = scene.kinematics()
        self.radius = radius
        self.arms = arms
        self.calls = 0

    def clearance_and_grad(self, q):
        self.calls += 1
        self.kin.update(q, jacobians=True)
        X, J = self.kin.task_positions(), self.kin.task_jacobians()
        v = X[1] - X[0]
        dist = float(np.linalg.norm(v))
        n = v / dist
        return dist - self.radius, n @ (J[1] - J[0])


@pytest.fixture(scope="module")
def approach(panda_pair):
    """The unconstrained approach from a free start (30 cm clearance): the hands are driven
    into each other at 0.2 m/s until they collide."""
    q0 = close_work_episode(ScenarioBuilder(panda_pair), 0).q0
    kin = panda_pair.kinematics()
    kin.update(q0)
    X = kin.task_positions()
    u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
    xdot = np.stack([0.2 * u, -0.2 * u])
    qs, _ = rollout(SelfCollisionController(panda_pair, []), q0, xdot, STEPS)
    return xdot, qs


def test_near_field_keeps_the_exact_clearance_at_the_margin(panda_pair, approach):
    xdot, free = approach
    gt = GroundTruth(panda_pair)
    assert gt.collided(free[-1])  # without the barrier the arms collide
    ctrl = SelfCollisionController(panda_pair, [], near_field=NearField(panda_pair))
    qs, results = rollout(ctrl, free[0], xdot, STEPS)
    assert all(r.status == "solved" for r in results)
    exact = np.array([gt.min_clearance(q) for q in qs[::20]] + [gt.min_clearance(qs[-1])])
    m = ctrl.settings.margin
    assert exact.min() >= m - 5e-4  # d ≥ min(d(0), m) − ε, on the meshes
    assert exact[-1] < m + 2e-3  # the constraint was active: the arms stopped at the margin
    reported = np.array([r.clearance for r in results])
    assert np.isfinite(reported[-1]) and reported[-1] >= m - 5e-4
    assert max(r.near_pairs for r in results) >= 1


def test_below_the_margin_clearance_never_decreases_and_rises(panda_pair, approach):
    _, free = approach
    gt = GroundTruth(panda_pair)
    d = np.array([gt.min_clearance(q) for q in free])
    start = free[int(np.flatnonzero(d < 0.004)[0])]  # 0–4 mm: below the 10 mm margin
    ctrl = SelfCollisionController(panda_pair, [], near_field=NearField(panda_pair))
    qs, results = rollout(ctrl, start, np.zeros((2, 3)), 300)
    assert all(r.status == "solved" for r in results)
    reported = np.array([r.clearance for r in results])
    assert np.diff(reported).min() > -1e-6  # non-decreasing below the margin
    assert reported[-1] > 0.009 and gt.min_clearance(qs[-1]) > 0.009  # pushed back to m


def test_clearance_source_invariant_and_per_pair_margin(panda_pair, approach):
    xdot, free = approach
    src = HandDistance(panda_pair, radius=0.15)
    d0 = src.clearance_and_grad(free[0])[0]
    ctrl = SelfCollisionController(
        panda_pair, [], clearance=[src], pair_margins={"left,right": 0.05}
    )
    qs, results = rollout(ctrl, free[0], xdot, STEPS)
    d = np.array([src.clearance_and_grad(q)[0] for q in qs])
    assert all(r.status == "solved" for r in results)
    assert d0 > 0.05 and d.min() >= 0.05 - 1e-4 and d[-1] < 0.052
    reported = np.array([r.clearance for r in results])
    np.testing.assert_allclose(reported, d[:-1], atol=1e-12)


def test_mix_of_gamma_model_clearance_source_and_near_field(panda_pair, approach):
    """Every row keeps its own invariant: the Γ model's bump lies on the path beyond the
    margin, so Γ stops the arms before the clearance rows need to."""
    xdot, free = approach
    model = bump_model(panda_pair, free[420], free[0])
    src = HandDistance(panda_pair, radius=0.15)
    ctrl = SelfCollisionController(
        panda_pair, [model], clearance=[src], near_field=NearField(panda_pair)
    )
    qs, results = rollout(ctrl, free[0], xdot, STEPS)
    assert all(r.status == "solved" for r in results)
    assert model.gamma_batch(qs).min() >= 2.0 - 1e-3
    assert min(src.clearance_and_grad(q)[0] for q in qs[::50]) >= 0.01 - 1e-4
    assert src.calls > STEPS


def test_qp_rows_of_the_clearance_barrier(panda_pair, approach):
    xdot, free = approach
    src = HandDistance(panda_pair, radius=0.15)
    nf = NearField(panda_pair)
    ctrl = SelfCollisionController(
        panda_pair, [], clearance=[src], near_field=nf, margin=0.02, limits=False
    )  # the velocity box's rows (with the limits: test_limits.py)
    q = free[440]
    qp = ctrl.build_qp(q, xdot)
    d, g = src.clearance_and_grad(q)
    lo, hi = ctrl.velocity_box(q)
    assert qp.n_in == 1 + nf.max_rows
    norm = np.linalg.norm(g)
    np.testing.assert_allclose(qp.C[0, :14], -g / norm, atol=1e-12)
    b = 10.0 * (d - 0.02)
    if b < 0:
        b = max(b, -0.5 * float(np.where(g > 0, hi, lo) @ g))
    assert qp.u[0] == pytest.approx(b / norm)
    st = nf.evaluate(q)
    k = st.count
    assert k >= 1
    np.testing.assert_allclose(
        np.linalg.norm(qp.C[1 : 1 + k, :14], axis=1), 1.0, atol=1e-12
    )  # normalised rows
    assert np.all(qp.C[1 + k :, :14] == 0.0) and np.all(qp.u[1 + k :] == 1.0)  # unused rows


class Far:
    def clearance_and_grad(self, q):
        return math.inf, np.zeros(14)


class Broken:
    def clearance_and_grad(self, q):
        return math.nan, np.zeros(14)


def test_source_with_nothing_near_adds_no_constraint_and_nan_stops(panda_pair, approach):
    xdot, free = approach
    plain = SelfCollisionController(panda_pair, []).step(free[0], xdot)
    far = SelfCollisionController(panda_pair, [], clearance=[Far()]).step(free[0], xdot)
    assert far.status == "solved" and far.clearance == math.inf
    np.testing.assert_allclose(far.qdot, plain.qdot, atol=1e-8)
    bad = SelfCollisionController(panda_pair, [], clearance=[Broken()]).step(free[0], xdot)
    assert bad.status == "zero" and bad.solver == "non-finite d" and not bad.qdot.any()


def test_bad_clearance_settings_are_refused(panda_pair):
    with pytest.raises(ControllerError, match="margin"):
        SelfCollisionController(panda_pair, [], margin=-0.01)
    with pytest.raises(ControllerError, match="pair_margins"):
        SelfCollisionController(panda_pair, [], pair_margins={"left,middle": 0.01})
    with pytest.raises(ControllerError, match="clearance_and_grad"):
        SelfCollisionController(panda_pair, [], clearance=[object()])
    with pytest.raises(ControllerError, match="activation"):
        SelfCollisionController(
            panda_pair, [], near_field=NearField(panda_pair, activation=0.03), margin=0.03
        )
    with pytest.raises(ControllerError, match="NearField"):
        SelfCollisionController(panda_pair, [], near_field=object())
