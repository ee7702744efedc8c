"""The exact near field inside the compiled control step (cpp/include/multiarm_sca/
nearfield_step.hpp): hull placements and joint Jacobians from the step's own kinematics, the
near field's rows filled in C++, against the Python step (Pinocchio's forward kinematics) on
closed-loop paths into contact; the cached bound shared across both; the switches and the
fallbacks to the Python step."""

from __future__ import annotations

import numpy as np
import pytest

from multiarm_sca.runtime import SelfCollisionController, native_step
from multiarm_sca.runtime import native as native_mod
from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.runtime.shipped import shipped_models
from multiarm_sca.scene import load_scene
from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

HAVE = (
    native_step.step_available()
    and hasattr(native_mod.module(), "NearFieldEvaluator")
    and hasattr(native_mod.module().NearFieldEvaluator, "attach_step")
)
needs_step = pytest.mark.skipif(not HAVE, reason="multiarm_sca_native without step + near field")


def _free_start(scene, seed: int) -> np.ndarray:
    """A random configuration whose hulls are all more than 10 cm apart."""
    rng = np.random.default_rng(seed)
    probe = NearField(scene, activation=0.1, native=False)
    for _ in range(200):
        q = rng.uniform(scene.lower, scene.upper)
        if probe.clearance_and_grad(q)[0] == np.inf:
            return q
    raise AssertionError("no free start")


def _pair(scene, **options):
    """A Python-step and a compiled-step controller with the near field (tight GJK)."""
    ctrls = []
    for flag in (False, True):
        nf = NearField(scene)
        nf.set_gjk(1e-12, 1000)
        ctrls.append(
            SelfCollisionController(
                scene,
                [],
                near_field=nf,
                margin=0.01,
                twist=True,
                eps_abs=1e-12,
                limits=False,
                native=flag,
                **options,
            )
        )
    return ctrls


def _hands_together(scene, kin, q) -> np.ndarray:
    """Twists that drive the first two hands into each other at 0.3 m/s (and turn them)."""
    kin.update(q)
    p = kin.task_positions()
    x = np.zeros((len(scene.arms), 6))
    u = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    x[0, :3] = 0.3 * u  # [m/s]
    x[1, :3] = -0.3 * u
    x[0, 5], x[1, 3] = 0.2, -0.2
    return x


@needs_step
@pytest.mark.parametrize("name", ["panda-pair", "examples/scenes/panda-ur5.toml"])
def test_compiled_near_field_step_equals_the_python_step(panda_pair, name):
    """Along a closed-loop path that drives the hands into each other, the compiled step
    (near field in C++) and the Python step give the same status, near pairs, clearance, QP
    rows and q̇ (to 1e-8) at the same q."""
    scene = panda_pair if name == "panda-pair" else load_scene(name)
    if name == "panda-pair":
        q = close_work_episode(ScenarioBuilder(scene), 0).q0
    else:
        q = _free_start(scene, 1)
    py, cc = _pair(scene)
    assert cc.compiled and not py.compiled and cc.compiled_reason == ""
    kin = scene.kinematics()
    near, closest = 0, np.inf
    for _ in range(400):
        x = _hands_together(scene, kin, q)
        a, b = py.step(q, x), cc.step(q, x)
        assert a.status == b.status == "solved"
        assert a.near_pairs == b.near_pairs
        assert abs(a.clearance - b.clearance) <= 1e-9 or a.clearance == b.clearance
        np.testing.assert_allclose(py._qp.C, cc._qp.C, rtol=0, atol=1e-8)
        np.testing.assert_allclose(py._qp.u, cc._qp.u, rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-8)
        sa, sb = py.near_field.state, cc.near_field.state
        k = sa.count
        np.testing.assert_array_equal(sa.pair[:k], sb.pair[:k])
        np.testing.assert_allclose(sa.distance[:k], sb.distance[:k], rtol=0, atol=1e-9)
        assert sa.min_distance == pytest.approx(sb.min_distance, abs=1e-9)
        near += a.near_pairs > 0
        closest = min(closest, a.clearance)
        q = np.clip(q + py.dt * a.qdot, scene.lower, scene.upper)
    assert near >= 50  # the path spends time in the near field
    assert closest < 0.015  # and reaches the margin (10 mm) closely
    # bounds() reads the placements the compiled step wrote
    np.testing.assert_allclose(py.near_field.bounds(), cc.near_field.bounds(), atol=1e-9)


@needs_step
def test_cached_bound_stays_consistent_across_jumps_and_direct_evaluations(panda_pair):
    """The compiled step and NearField.evaluate share one cached bound: jumps between far and
    near configurations, resets and direct evaluations in between give the rows a fresh
    near field computes from scratch."""
    ep = close_work_episode(ScenarioBuilder(panda_pair), 0)
    s = np.concatenate([[0.0, 0.4], np.linspace(0.75, 1.1, 30)])
    Q = np.clip(ep.q0 + s[:, None] * (ep.q_goal - ep.q0), panda_pair.lower, panda_pair.upper)
    order = [0, 31, 1, 20, 20, 5, 30, 0, 25, 26, 27, 2, 31]
    py, cc = _pair(panda_pair)
    x = np.zeros((2, 6))
    checked = 0
    for i, j in enumerate(order):
        if i == 6:
            cc.reset()
            py.reset()
        if i % 3 == 2:  # a direct evaluation elsewhere moves the shared cached bound
            cc.near_field.evaluate(Q[(j + 7) % len(Q)])
        a, b = py.step(Q[j], x), cc.step(Q[j], x)
        fresh = NearField(panda_pair)
        fresh.set_gjk(1e-12, 1000)
        st = fresh.evaluate(Q[j])
        sb = cc.near_field.state
        assert a.near_pairs == b.near_pairs == st.count
        np.testing.assert_array_equal(sb.pair[: st.count], st.pair[: st.count])
        np.testing.assert_allclose(sb.distance[: st.count], st.distance[: st.count], atol=1e-9)
        np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-8)
        checked += st.count > 0
    assert checked >= 5


@needs_step
def test_compiled_near_field_with_gamma_models_and_sources(panda_pair):
    """With a Γ model and a clearance source beside the near field, the compiled step still
    gives the Python step's rows and q̇."""
    models = shipped_models(panda_pair)
    ep = close_work_episode(ScenarioBuilder(panda_pair), 0)
    for sources in ((), (NearField(panda_pair, native=False),)):
        ctrls = []
        for flag in (False, True):
            nf = NearField(panda_pair)
            nf.set_gjk(1e-12, 1000)
            ctrls.append(
                SelfCollisionController(
                    panda_pair,
                    models,
                    near_field=nf,
                    clearance=sources,
                    margin=0.01,
                    twist=True,
                    eps_abs=1e-12,
                    limits=False,
                    native=flag,
                )
            )
        py, cc = ctrls
        assert cc.compiled, cc.compiled_reason
        kin = panda_pair.kinematics()
        q = ep.q0
        for _ in range(120):
            x = _hands_together(panda_pair, kin, q)
            a, b = py.step(q, x), cc.step(q, x)
            assert a.status == b.status and a.near_pairs == b.near_pairs
            np.testing.assert_allclose(a.gamma, b.gamma, rtol=0, atol=1e-9)
            np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-8)
            q = np.clip(q + py.dt * a.qdot, panda_pair.lower, panda_pair.upper)


@needs_step
def test_fallback_rows_of_the_compiled_near_field(panda_pair):
    """In contact the fallback QP gets the near field's rows from the compiled step's state,
    as on the Python step."""
    ep = close_work_episode(ScenarioBuilder(panda_pair), 0)
    q = np.clip(ep.q0 + 1.1 * (ep.q_goal - ep.q0), panda_pair.lower, panda_pair.upper)
    py, cc = _pair(panda_pair)
    fa, fb = py.build_fallback_qp(q), cc.build_fallback_qp(q)
    assert py.near_field.state.count == cc.near_field.state.count > 0
    np.testing.assert_allclose(fa.C, fb.C, rtol=0, atol=1e-8)
    np.testing.assert_allclose(fa.u, fb.u, rtol=0, atol=1e-8)


def test_python_near_field_keeps_the_python_step(panda_pair, monkeypatch):
    """A near field on its Python path (or the switches) keeps the controller on the Python
    step, with the reason; native=True then refuses."""
    ctrl = SelfCollisionController(panda_pair, [], near_field=NearField(panda_pair, native=False))
    assert not ctrl.compiled
    if native_step.step_available():
        assert "near field runs in Python" in ctrl.compiled_reason
        with pytest.raises(ControllerError, match="near field runs in Python"):
            SelfCollisionController(
                panda_pair, [], near_field=NearField(panda_pair, native=False), native=True
            )
    off = SelfCollisionController(panda_pair, [], near_field=NearField(panda_pair), native=False)
    assert not off.compiled and "switched off" in off.compiled_reason
    monkeypatch.setenv(native_mod.ENV, "0")
    env = SelfCollisionController(panda_pair, [], near_field=NearField(panda_pair))
    assert not env.compiled and not env.near_field.native
    res = env.step(panda_pair.home, np.zeros((2, 3)))
    assert res.status in ("solved", "fallback", "zero")


class _Against:
    """A clearance source at distance 0 whose gradient opposes the near field's first row."""

    def __init__(self, grad: np.ndarray):
        self.grad = grad

    def clearance_and_grad(self, q):
        return 0.0, self.grad.copy()


@needs_step
def test_infeasible_near_field_step_falls_back_as_the_python_step(panda_pair):
    """A clearance source that demands the opposite of the near field's closest row makes the
    control QP infeasible: the compiled step (near field in C++, the source's row from Python)
    and the Python step both return the fallback's q̇; a feasible step follows."""
    ep = close_work_episode(ScenarioBuilder(panda_pair), 0)
    q = np.clip(ep.q0 + 1.05 * (ep.q_goal - ep.q0), panda_pair.lower, panda_pair.upper)
    probe = NearField(panda_pair)
    probe.set_gjk(1e-12, 1000)
    d, g = probe.clearance_and_grad(q)
    assert d < 0.01  # below the margin: the near field's row pushes along g
    src = _Against(-g)
    ctrls = []
    for flag in (False, True):
        nf = NearField(panda_pair)
        nf.set_gjk(1e-12, 1000)
        ctrls.append(
            SelfCollisionController(
                panda_pair,
                [],
                near_field=nf,
                clearance=[src],
                margin=0.01,
                twist=True,
                native=flag,
                limits=False,
            )
        )
    py, cc = ctrls
    assert cc.compiled
    x = np.zeros((2, 6))
    a, b = py.step(q, x), cc.step(q, x)
    assert a.status == b.status == "fallback"
    assert a.near_pairs == b.near_pairs > 0
    assert a.solver.split(";")[0] == b.solver.split(";")[0]  # the same refusal
    # rows equal to 1e-14; the fallback QP is solved to eps_abs = 1e-9 in residuals that its
    # slack weight σ = 1e6 scales up: q̇ agree to that (3e-5 measured here with 8 rows)
    np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-4)
    src.grad = np.zeros_like(g)  # no opposing demand: solved again
    again = py.step(q, x), cc.step(q, x)
    assert again[0].status == again[1].status and again[0].ok  # (colliding where d < 0)


@needs_step
def test_one_near_field_shared_by_two_compiled_controllers(panda_pair):
    """Two compiled controllers stepping one NearField at different configurations each read
    the counts of their own evaluation (the shared state is the last evaluation's, as on the
    Python path)."""
    ep = close_work_episode(ScenarioBuilder(panda_pair), 0)
    far = ep.q0
    near = np.clip(ep.q0 + 1.05 * (ep.q_goal - ep.q0), panda_pair.lower, panda_pair.upper)
    nf = NearField(panda_pair)
    a = SelfCollisionController(panda_pair, [], near_field=nf, margin=0.01)
    b = SelfCollisionController(panda_pair, [], near_field=nf, margin=0.01)
    assert a.compiled and b.compiled
    fresh = NearField(panda_pair, native=False)
    want = fresh.evaluate(near).count
    assert want > 0 and fresh.evaluate(far).count == 0
    x = np.zeros((2, 3))
    for _ in range(3):
        assert a.step(near, x).near_pairs == want
        assert b.step(far, x).near_pairs == 0
        assert nf.state.count == 0
