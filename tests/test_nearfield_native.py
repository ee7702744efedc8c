"""The compiled near field (``multiarm_sca_native.NearFieldEvaluator``) against the Python path:
the same hulls, the same rows (distances, witness-point gradients, pairs, arm pairs, overflow)
on the same sequence of configurations, the same controller output; the fallback when the
extension or its near field is missing."""

from __future__ import annotations

import numpy as np
import pytest

from _tolerance import QP_QDOT_TOL
from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.runtime import native as native_mod
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

HAVE_NATIVE = native_mod.available() and hasattr(native_mod.module(), "NearFieldEvaluator")
needs_native = pytest.mark.skipif(not HAVE_NATIVE, reason="multiarm_sca_native has no near field")


@pytest.fixture(scope="module")
def approach(panda_pair):
    """Configurations from a close-work start to its goal (8–30 mm exact clearance) and a bit
    beyond, into contact: pairs far, near, touching and overlapping."""
    ep = close_work_episode(ScenarioBuilder(panda_pair), 0)
    s = np.concatenate([[0.0, 0.4], np.linspace(0.75, 1.1, 118)])[:, None]
    Q = ep.q0 + s * (ep.q_goal - ep.q0)
    return np.clip(Q, panda_pair.lower, panda_pair.upper)


def _rows(st):
    k = st.count
    return (
        k,
        st.overflow,
        st.distance[:k].copy(),
        st.grad[:k].copy(),
        st.pair[:k].copy(),
        st.arm_pair[:k].copy(),
    )


@needs_native
@pytest.mark.parametrize("max_rows", [8, 2])
def test_compiled_rows_equal_the_python_rows(panda_pair, approach, max_rows):
    kw = {"activation": 0.05, "max_rows": max_rows, "witness_smoothing": 0.001}
    py = NearField(panda_pair, native=False, **kw)  # the smoothed witnesses too
    cc = NearField(panda_pair, native=True, **kw)
    assert cc.native and not py.native
    kin = panda_pair.kinematics()
    counts, overflow = [], 0
    for q in approach:
        kin.update(q, jacobians=True)
        a = _rows(py.evaluate_from_data(kin.data))
        b = _rows(cc.evaluate_from_data(kin.data))
        assert a[:2] == b[:2]
        np.testing.assert_array_equal(a[4], b[4])
        np.testing.assert_array_equal(a[5], b[5])
        np.testing.assert_array_equal(a[2], b[2])  # the same coal calls: the same distances
        np.testing.assert_allclose(a[3], b[3], rtol=0, atol=1e-12)  # summation order only
        np.testing.assert_allclose(  # the smoothed row distances: summation order only
            py.state.value[: a[0]], cc.state.value[: b[0]], rtol=0, atol=1e-12
        )
        counts.append(a[0])
        overflow += a[1]
    assert py.exact_calls == cc.exact_calls > 0
    assert min(counts) == 0 and max(counts) >= 2  # far, then several pairs near
    if max_rows == 2:
        assert overflow > 0  # the truncation to the closest rows is exercised
    # the last states overlap: negative (signed) distances on both paths
    assert min(a[2].min(initial=np.inf), b[2].min(initial=np.inf)) < 0


@needs_native
def test_compiled_gradient_matches_finite_differences(panda_pair, approach):
    nf = NearField(panda_pair, activation=0.05, native=True, witness_smoothing=0.0)
    nf.set_gjk(1e-12, 1000)
    h = 1e-5
    checked = 0
    for q in approach[40:100:6]:
        st = nf.evaluate(q)
        count, dist, grad, pairs = st.count, st.distance.copy(), st.grad.copy(), st.pair.copy()
        for r in range(min(count, 3)):
            if dist[r] <= 1e-4:  # touching hulls: the witness points may not be unique
                continue
            fd = np.zeros(panda_pair.n_active)
            for k in range(panda_pair.n_active):
                vals = []
                for sign in (1.0, -1.0):
                    qq = q.copy()
                    qq[k] += sign * h
                    s2 = nf.evaluate(qq)
                    row = np.flatnonzero(s2.pair[: s2.count] == pairs[r])
                    vals.append(s2.distance[row[0]])
                fd[k] = (vals[0] - vals[1]) / (2 * h)
            np.testing.assert_allclose(grad[r], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))
            checked += 1
    assert checked >= 3


@needs_native
def test_controller_gives_the_same_velocities_on_both_paths(panda_pair, approach):
    ctrls = [
        SelfCollisionController(  # both on the Python step: only the near field differs
            panda_pair,
            [],
            near_field=NearField(panda_pair, native=flag),
            margin=0.01,
            native=False,
        )
        for flag in (False, True)
    ]
    xdot = np.array([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]])
    near = 0
    for q in approach[:80]:
        a, b = (c.step(q, xdot) for c in ctrls)
        assert a.status == b.status
        assert a.near_pairs == b.near_pairs and a.clearance == b.clearance
        # the compiled step's exact solve against proxsuite's (tests/_tolerance.py)
        np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=QP_QDOT_TOL)
        near += a.near_pairs > 0
    assert near >= 10


def test_native_true_without_the_compiled_near_field_is_refused(panda_pair, monkeypatch):
    class Bare:  # an extension built without coal: no NearFieldEvaluator
        pass

    monkeypatch.setattr(native_mod, "_module", Bare())
    with pytest.raises(ImportError, match="without the near field"):
        NearField(panda_pair, native=True)
    nf = NearField(panda_pair)  # default: the Python path
    assert not nf.native
    st = nf.evaluate(panda_pair.home)
    assert st.count >= 0


def test_the_switch_turns_the_compiled_path_off(panda_pair, monkeypatch):
    monkeypatch.setenv(native_mod.ENV, "0")
    assert not NearField(panda_pair).native
    with pytest.raises(ValueError, match="GJK"):
        NearField(panda_pair, native=False).set_gjk(0.0, 10)


@needs_native
def test_compiled_rows_in_the_qp_equal_the_python_rows(panda_pair, approach):
    """The QP rows written in C++ (margin per arm pair, the push cap below the margin, inactive
    rows beyond the count) equal those of fill_clearance_rows."""
    ctrls = [
        SelfCollisionController(
            panda_pair,
            [],
            near_field=NearField(panda_pair, native=flag),
            margin=0.01,
            pair_margins={"left,right": 0.012},
            native=False,  # the Python step: the rows of fill_rows
        )
        for flag in (False, True)
    ]
    xdot = np.zeros((2, 3))
    below = 0
    for q in approach[::3]:
        a, b = (c.build_qp(q, xdot) for c in ctrls)
        fa, fb = (c.build_fallback_qp(q) for c in ctrls)
        np.testing.assert_allclose(a.C, b.C, rtol=0, atol=1e-14)
        # bounds: faded ones add the box's largest row value (a sum in another order)
        np.testing.assert_allclose(a.u, b.u, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(fa.C, fb.C, rtol=0, atol=1e-14)
        np.testing.assert_allclose(fa.u, fb.u, rtol=1e-13, atol=1e-14)
        assert a.finite and b.finite
        st = ctrls[1].near_field.state
        below += bool(st.count and st.distance[: st.count].min() < 0.012)
    assert below >= 3
