"""Exact near field: distances against the exact mesh distance, gradients against finite
differences, the broad-phase bounds as true lower bounds, the empty case."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.sim.ground_truth import GroundTruth


@pytest.fixture(scope="module")
def near_surface(panda_pair):
    """Free configurations within a few mm of contact (bisection between free and collided
    uniform draws), each stepped back from the surface by a different amount."""
    rng = np.random.default_rng(7)
    lab = CollisionLabeller(panda_pair, n_threads=1)
    gt = GroundTruth(panda_pair)
    Q = rng.uniform(panda_pair.lower, panda_pair.upper, size=(3000, panda_pair.n_active))
    L = lab.label(Q)
    free, col = Q[L > 0], Q[L < 0]
    out = []
    for i in range(12):
        a, b = free[i], col[i]
        for _ in range(22):
            m = 0.5 * (a + b)
            a, b = (a, m) if gt.collided(m) else (m, b)
        step = (a - b) / np.linalg.norm(a - b)
        q = np.clip(a + 0.02 * (i % 4) * step, panda_pair.lower, panda_pair.upper)
        if not gt.collided(q):
            out.append(q)
    return np.array(out), gt


def test_distance_equals_the_exact_mesh_distance_near_contact(panda_pair, near_surface):
    Q, gt = near_surface
    nf = NearField(panda_pair, activation=0.05)
    checked = 0
    for q in Q:
        truth = gt.min_clearance(q)
        st = nf.evaluate(q)
        if truth < 0.04:  # then the closest pair is within the activation distance
            assert st.count >= 1
            assert abs(st.min_distance - truth) < 1e-3  # hulls within 1 mm of the meshes
            assert st.min_distance <= truth + 1e-9  # a hull contains its mesh
            checked += 1
    assert checked >= 6


def test_gradient_matches_finite_differences(panda_pair, near_surface):
    Q, _ = near_surface
    nf = NearField(panda_pair, activation=0.05, witness_smoothing=0.0)  # coal's witnesses
    nf.set_gjk(1e-12, 1000)  # GJK to round-off, so that differences resolve
    h = 1e-5
    for q in Q[:6]:
        st = nf.evaluate(q)
        count, dist, grad, pairs = st.count, st.distance.copy(), st.grad.copy(), st.pair.copy()
        assert count >= 1
        for r in range(min(count, 4)):
            if dist[r] <= 1e-4:  # touching hulls: the witness points may not be unique
                continue
            fd = np.zeros(panda_pair.n_active)
            for k in range(panda_pair.n_active):
                e = np.zeros(panda_pair.n_active)
                e[k] = h
                vals = []
                for qq in (q + e, q - e):
                    s2 = nf.evaluate(qq)
                    row = np.flatnonzero(s2.pair[: s2.count] == pairs[r])
                    vals.append(s2.distance[row[0]])
                fd[k] = (vals[0] - vals[1]) / (2 * h)
            np.testing.assert_allclose(grad[r], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))
            assert np.abs(grad[r]).max() > 1e-3  # not a vanishing gradient


def test_broad_phase_bounds_are_lower_bounds(panda_pair):
    nf = NearField(panda_pair, activation=0.05)
    rng = np.random.default_rng(3)
    gm, gd = nf.geom_model, nf.geom_data
    for _ in range(5):
        q = rng.uniform(panda_pair.lower, panda_pair.upper)
        nf.evaluate(q)
        beta = nf.bounds()
        exact = np.array([pin.computeDistance(gm, gd, int(k)).min_distance for k in nf.pairs])
        assert np.all(beta <= exact + 1e-9)
        # every pair within the activation distance was computed exactly
        st = nf.state
        assert set(np.flatnonzero(exact < nf.activation)) <= set(
            np.searchsorted(nf.pairs, st.pair[: st.count])
        )


def test_far_apart_computes_no_exact_pair(panda_pair):
    nf = NearField(panda_pair, activation=0.01)
    q = panda_pair.home.copy()
    q[0], q[7] = 2.5, 2.5  # both arms turned away from each other
    q[3] = q[10] = -2.0
    gt = GroundTruth(panda_pair)
    assert gt.min_clearance(q) > 0.2
    st = nf.evaluate(q)
    assert st.count == 0 and st.min_distance == math.inf
    d, g = nf.clearance_and_grad(q)
    assert d == math.inf and not g.any()


def test_bad_settings_are_refused(panda_pair):
    with pytest.raises(ValueError, match="activation"):
        NearField(panda_pair, activation=0.0)
    with pytest.raises(ValueError, match="max_rows"):
        NearField(panda_pair, max_rows=0)
    with pytest.raises(ValueError, match="arm pair"):
        NearField(panda_pair, arm_pairs=[5])


@pytest.mark.parametrize("native", [False, None])
def test_cached_bound_skips_only_pairs_beyond_the_activation_distance(panda_pair, native):
    """A near field that carries its cached bound over a sequence (small steps, then jumps)
    keeps the same rows as a new near field at each configuration, with fewer exact pairs."""
    from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

    ep = close_work_episode(ScenarioBuilder(panda_pair), 1)
    s = np.linspace(0.8, 1.05, 60)[:, None]
    Q = np.clip(ep.q0 + s * (ep.q_goal - ep.q0), panda_pair.lower, panda_pair.upper)
    rng = np.random.default_rng(5)
    Q = np.vstack([Q, Q[rng.permutation(len(Q))[:20]]])  # jumps back and forth
    nf = NearField(panda_pair, native=native, activation=0.03)
    fresh_calls, rows = 0, 0
    for q in Q:
        st = nf.evaluate(q)
        ref = NearField(panda_pair, native=native, activation=0.03)
        st2 = ref.evaluate(q)
        fresh_calls += ref.exact_calls
        assert (st.count, st.overflow) == (st2.count, st2.overflow)
        np.testing.assert_array_equal(st.pair[: st.count], st2.pair[: st2.count])
        np.testing.assert_allclose(st.distance[: st.count], st2.distance[: st2.count], atol=2e-6)
        rows += st.count
    assert rows > 20
    assert nf.exact_calls < 0.5 * fresh_calls
