"""The near field as a function of q alone (no dependence on earlier evaluations, on both
paths) and without steps in its rows: rows fade in and out at the activation distance, and the
smoothed witness points keep the gradient continuous where the closest features switch."""

from __future__ import annotations

import numpy as np
import pytest

from _tolerance import QP_QDOT_TOL
from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.runtime import native as native_mod
from multiarm_sca.runtime.nearfield import (
    FULL_ABOVE_MARGIN,
    NearField,
    fade_rows,
    fade_weight,
    soft_gap,
    soft_support,
)
from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

HAVE_NATIVE = native_mod.available() and hasattr(native_mod.module(), "NearFieldEvaluator")
PATHS = [False, pytest.param(True, marks=pytest.mark.skipif(not HAVE_NATIVE, reason="no C++"))]


@pytest.fixture(scope="module")
def into_contact(panda_pair):
    """A close-work approach continued deep into contact (free, touching, penetrating)."""
    ep = close_work_episode(ScenarioBuilder(panda_pair), 1)
    s = np.linspace(0.8, 2.6, 90)[:, None]
    return np.clip(ep.q0 + s * (ep.q_goal - ep.q0), panda_pair.lower, panda_pair.upper)


@pytest.mark.parametrize("delta", [0.0, 0.001])
@pytest.mark.parametrize("native", PATHS)
def test_rows_are_a_function_of_q_alone(panda_pair, into_contact, native, delta):
    """A near field that evaluated a sequence (forwards, then jumps back and forth) gives at
    every q the rows of a new near field: GJK starts from the same guess every time."""
    rng = np.random.default_rng(2)
    Q = np.vstack([into_contact, into_contact[rng.permutation(len(into_contact))[:30]]])
    nf = NearField(panda_pair, native=native, witness_smoothing=delta)
    worst, free, pen = 0.0, 0, 0
    for q in Q:
        st = nf.evaluate(q)
        ref = NearField(panda_pair, native=native, witness_smoothing=delta).evaluate(q)
        k = st.count
        assert (k, st.overflow) == (ref.count, ref.overflow)
        np.testing.assert_array_equal(st.pair[:k], ref.pair[:k])
        np.testing.assert_allclose(st.distance[:k], ref.distance[:k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.value[:k], ref.value[:k], rtol=0, atol=1e-12)
        worst = max(worst, float(np.abs(st.grad[:k] - ref.grad[:k]).max(initial=0.0)))
        free += int(np.sum(st.distance[:k] > 0))
        pen += int(np.sum(st.distance[:k] < 0))
    assert worst <= 1e-9  # [m/rad]
    assert free >= 20 and pen >= 20


def test_fade_weight_is_smooth_and_spans_the_band():
    act, fade, m = 0.03, 0.01, 0.01
    d = np.linspace(0.0, 0.04, 40001)
    w = fade_weight(d, np.full_like(d, m), act, fade)
    assert np.all(w[d <= act - fade] == 1.0) and np.all(w[d >= act] == 0.0)
    assert np.all(np.diff(w) <= 0.0)  # monotone
    dw = np.diff(w) / np.diff(d)
    assert np.abs(dw).max() <= 1.5 / fade + 1e-6  # the smoothstep's steepest slope
    assert np.abs(np.diff(dw)).max() < 1.0  # no step in the slope (C¹) [1/m per grid step]
    # the band never reaches within FULL_ABOVE_MARGIN of a large margin
    big = fade_weight(np.array([0.04 + FULL_ABOVE_MARGIN]), np.array([0.04]), 0.05, 0.01)
    assert big[0] == 1.0
    assert fade_weight(np.array([0.02]), np.array([0.01]), 0.03, 0.0)[0] == 1.0  # no fade


def test_fade_rows_leaves_a_row_at_zero_weight_inactive_in_the_box():
    rng = np.random.default_rng(4)
    C = rng.normal(size=(3, 5))
    lo, hi = -rng.uniform(0.5, 2, 5), rng.uniform(0.5, 2, 5)
    u0 = np.array([-0.3, 0.1, 5.0])
    for w, want_inactive in ((np.zeros(3), True), (np.ones(3), False)):
        u = u0.copy()
        fade_rows(C, u, w, lo, hi)
        best = np.maximum(C * hi, C * lo).sum(axis=1)
        if want_inactive:
            assert np.all(u >= best - 1e-12)  # every q̇ of the box satisfies the rows
        else:
            np.testing.assert_array_equal(u, u0)
    # u is continuous in w
    us = []
    for t in np.linspace(0, 1, 101):
        u = u0.copy()
        fade_rows(C, u, np.full(3, t), lo, hi)
        us.append(u)
    assert np.abs(np.diff(np.array(us), axis=0)).max() <= 0.011 * np.abs(best - u0).max()


def test_soft_support_bounds_the_support():
    rng = np.random.default_rng(6)
    V = rng.normal(size=(50, 3))
    n = np.array([0.0, 0.0, 1.0])
    delta = 0.01
    Sa, _, ca = soft_support(V, n, 0, delta)
    Sb, _, cb = soft_support(V, n, 1, delta)
    top, bottom = V[:, 2].max(), V[:, 2].min()
    assert top <= Sa <= top + delta * np.log(len(V)) + 1e-15
    assert bottom - delta * np.log(len(V)) - 1e-15 <= Sb <= bottom
    assert np.all(np.linalg.eigvalsh(ca) >= -1e-15) and np.all(np.linalg.eigvalsh(cb) >= -1e-15)
    # a flat face: the point is the face's centre, S = top + δ·log(number of its corners)
    sq = np.array([[x, y, 1.0] for x in (-1, 1) for y in (-1, 1)] + [[0, 0, 0.0]])
    S, p, _ = soft_support(sq, n, 0, 1e-3)
    np.testing.assert_allclose(p, [0, 0, 1], atol=1e-12)
    assert abs(S - 1.0 - 1e-3 * np.log(4)) < 1e-12


def test_soft_witness_moves_continuously_where_the_support_switches():
    """A flat square face tilting through parallel to the other hull's face: the support
    vertex (coal's witness) jumps between opposite corners (20 cm), the soft witness point
    crosses over continuously."""
    sq = np.array([[x, y, 0.0] for x in (-0.1, 0.1) for y in (-0.1, 0.1)])
    n = np.array([0.0, 0.0, 1.0])
    hard, soft = [], []
    for th in np.linspace(-0.05, 0.05, 1001):  # 0.1 mrad steps
        c, s_ = np.cos(th), np.sin(th)
        V = sq @ np.array([[c, 0, -s_], [0, 1, 0], [s_, 0, c]]).T
        hard.append(V[np.argmax(V @ n)])
        soft.append(soft_support(V, n, 0, 0.002)[1])
    hard_step = np.linalg.norm(np.diff(hard, axis=0), axis=1).max()
    soft_step = np.linalg.norm(np.diff(soft, axis=0), axis=1).max()
    assert hard_step > 0.19  # one corner to the other
    assert soft_step < 0.01 * hard_step


def test_soft_gap_is_below_the_distance_and_best_along_its_direction():
    """Two boxes 5 cm apart, one turned: the soft gap is ≤ the hard gap along its direction
    (≤ the distance), at most δ·log k per hull below it, and no direction near the result
    gives a larger soft gap."""
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.05
    c, s_ = np.cos(0.3), np.sin(0.3)
    VB = cube @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]).T + [0.2, 0.01, 0.0]
    delta = 0.002
    x = np.array([1.0, 0.0, 0.0])
    u, F, _, _ = soft_gap(cube, VB, x, delta)
    assert F >= soft_support(VB, x, 1, delta)[0] - soft_support(cube, x, 0, delta)[0]
    d = (VB @ u).min() - (cube @ u).max()
    assert d - 2 * delta * np.log(8) <= F <= d + 1e-15
    rng = np.random.default_rng(1)
    for _ in range(50):
        v = u + 1e-3 * rng.normal(size=3)
        v /= np.linalg.norm(v)
        Fv = soft_support(VB, v, 1, delta)[0] - soft_support(cube, v, 0, delta)[0]
        assert Fv <= F + 1e-9


def test_soft_gap_gradient_matches_finite_differences(panda_pair, into_contact):
    """With witness smoothing a free row's value is the soft support gap at its best direction
    and its gradient the envelope's ``uᵀ(J_{p̃_B} − J_{p̃_A})``: finite differences of the value
    itself (the direction re-optimised at every q) agree; d̃ ≤ d."""
    nf = NearField(panda_pair, native=False, witness_smoothing=0.001)
    nf.set_gjk(1e-12, 1000)
    h = 1e-6
    checked = 0
    for q in into_contact[2:40:4]:
        st = nf.evaluate(q)
        k = st.count
        d, v, g, pairs = (x[:k].copy() for x in (st.distance, st.value, st.grad, st.pair))
        assert np.all(v <= d + 1e-12)
        P = nf._placements_now()
        for r in range(k):  # never below the soft gap along coal's normal (ascent only)
            if d[r] <= 1e-4:
                continue
            res = nf.geom_data.distanceResults[int(pairs[r])]
            n = (res.getNearestPoint2() - res.getNearestPoint1()) / d[r]
            ha, hb = nf.hull_pairs[int(pairs[r])]
            VA, VB = (nf.hull_vertices[h] @ P[h, :9].reshape(3, 3) + P[h, 9:] for h in (ha, hb))
            at_n = soft_support(VB, n, 1, 0.001)[0] - soft_support(VA, n, 0, 0.001)[0]
            assert v[r] >= at_n - 1e-11  # SOFT_GAP_SLACK per step
        for r in range(min(k, 2)):
            if d[r] <= 1e-4:
                continue
            fd = np.zeros(panda_pair.n_active)
            for j in range(panda_pair.n_active):
                vals = []
                for sgn in (1.0, -1.0):
                    qq = q.copy()
                    qq[j] += sgn * h
                    s2 = nf.evaluate(qq)
                    vals.append(s2.value[np.flatnonzero(s2.pair[: s2.count] == pairs[r])[0]])
                fd[j] = (vals[0] - vals[1]) / (2 * h)
            np.testing.assert_allclose(g[r], fd, atol=1e-4 * max(1.0, np.abs(fd).max()))
            checked += 1
    assert checked >= 5


def test_rows_have_no_step_at_the_activation_distance(panda_pair):
    """Moving a pair through the activation distance in small steps changes its QP row bound
    by a small amount per step (faded), where it used to switch on at once."""
    ep = close_work_episode(ScenarioBuilder(panda_pair), 1)
    s = np.linspace(0.0, 1.0, 600)[:, None]
    Q = np.clip(ep.q0 + s * (ep.q_goal - ep.q0), panda_pair.lower, panda_pair.upper)
    xdot = np.zeros((2, 6))
    out = {}
    for fade in (0.0, 0.01):
        c = SelfCollisionController(
            panda_pair, [], twist=True, margin=0.01, limits=False,
            near_field=NearField(panda_pair, native=False, fade=fade, activation=0.03),
            native=False,
        )  # fmt: skip
        rows = c._near_rows
        n = panda_pair.n_active
        cuts = []
        for q in Q:
            qp = c.build_qp(q, xdot)
            Cr, lo, hi = qp.C[rows, :n], qp.l_box[:n], qp.u_box[:n]
            best = np.maximum(Cr * hi, Cr * lo).sum(axis=1)  # each row's largest value in the box
            cuts.append(np.maximum(best - qp.u[rows], 0.0).sum())  # what the rows cut off
        cuts = np.array(cuts)
        assert cuts.max() > 0  # the rows act on the path
        out[fade] = np.abs(np.diff(cuts))
    assert out[0.0].max() > 10 * out[0.01].max()


@pytest.mark.skipif(not HAVE_NATIVE, reason="multiarm_sca_native has no near field")
def test_compiled_and_numpy_controllers_agree_along_a_long_sequence(panda_pair):
    """The compiled step with the compiled near field and the Python step with the numpy near
    field, each carrying its own history (warm starts, cached bounds), fed the same 600 inputs
    of a closed loop that drives the hands into each other and turns them: the same q̇ at
    every step (the QP solved to eps_abs = 1e-9)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from _nearfield_step_vectors import _hands_together

    ctrls = [
        SelfCollisionController(
            panda_pair, [], near_field=NearField(panda_pair, native=flag), margin=0.01,
            twist=True, native=flag,
        )
        for flag in (True, False)
    ]  # fmt: skip
    assert ctrls[0].compiled and not ctrls[1].near_field.native
    kin = panda_pair.kinematics()
    q = close_work_episode(ScenarioBuilder(panda_pair), 0).q0
    worst, near = 0.0, 0
    for _ in range(600):
        x = _hands_together(kin, q)
        a, b = (c.step(q, x) for c in ctrls)
        assert a.status == b.status == "solved"
        worst = max(worst, float(np.abs(a.qdot - b.qdot).max()))
        near += a.near_pairs > 0
        q = np.clip(q + 0.002 * a.qdot, panda_pair.lower, panda_pair.upper)
    assert near >= 200  # the rows act over much of the sequence
    assert worst <= QP_QDOT_TOL  # [rad/s]: the two paths' solvers (tests/_tolerance.py)


@pytest.mark.parametrize("native", PATHS)
def test_arms_in_contact_are_freed_within_a_second_with_a_zero_command(
    panda_pair, into_contact, native
):
    """Faded rows are full in contact (w = 1 below the band): from an overlap the rows push the
    arms apart, free within 1 s with a zero command, then to the margin's side."""
    from multiarm_sca.sim.ground_truth import GroundTruth

    gt = GroundTruth(panda_pair)
    q = into_contact[45].copy()
    assert gt.collided(q)
    ctrl = SelfCollisionController(
        panda_pair, [], twist=True, margin=0.01, near_field=NearField(panda_pair, native=native),
        native=native,
    )  # fmt: skip
    x = np.zeros((2, 6))
    free_at = None
    for k in range(500):  # 1 s at 2 ms
        q = np.clip(q + 0.002 * ctrl.step(q, x).qdot, panda_pair.lower, panda_pair.upper)
        if free_at is None and not gt.collided(q):
            free_at = k
    assert free_at is not None and free_at < 500
    assert not gt.collided(q) and gt.min_clearance(q) > 0.0
