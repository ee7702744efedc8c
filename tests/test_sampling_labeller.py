"""Collision labeller: closed-form answers on a hand-written scene, agreement with a plain
``pin.computeCollisions`` loop on panda-pair."""

import numpy as np
import pinocchio as pin
import pytest

from _dataset_helpers import BOXES, DATA
from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.scene import JointVectorError, SceneError, load_scene


@pytest.fixture(scope="module")
def boxes():
    return load_scene(BOXES)


def _closed_form_grid(rng, n=4000):
    Q = rng.uniform(0.0, 0.6, size=(n, 2))
    s = Q.sum(axis=1)
    return Q[np.abs(s - 0.8) > 1e-6]


def test_labels_match_closed_form(boxes, rng):
    Q = _closed_form_grid(rng)
    expected = np.where(Q.sum(axis=1) >= 0.8, -1, 1)
    for n_threads in (1, 2):
        lab = CollisionLabeller(boxes, n_threads=n_threads)
        got = lab.label(Q)
        assert got.dtype == np.int8
        np.testing.assert_array_equal(got, expected)
    assert 0.2 < (expected == -1).mean() < 0.6  # both classes well represented


def test_contact_counts_as_collided(boxes):
    lab = CollisionLabeller(boxes, n_threads=1)
    np.testing.assert_array_equal(lab.label(np.array([[0.4, 0.4], [0.4, 0.39]])), [-1, 1])


def test_distance_is_the_gap(boxes, rng):
    Q = _closed_form_grid(rng, 300)
    d = CollisionLabeller(boxes, n_threads=1).distance(Q)
    gap = 0.8 - Q.sum(axis=1)
    free = gap > 0
    np.testing.assert_allclose(d[free], gap[free], atol=1e-9)
    assert np.all(d[~free] <= 1e-12)


def test_bad_q_rejected(boxes):
    lab = CollisionLabeller(boxes, n_threads=1)
    with pytest.raises(JointVectorError):
        lab.label(np.array([[0.7, 0.0]]))
    with pytest.raises(JointVectorError):
        lab.label(np.zeros((3, 3)))
    with pytest.raises(SceneError, match="two arms"):
        CollisionLabeller(boxes, arm_pair=("a",))


def _loop_labels(scene, gm, Q):
    data, gd = scene.model.createData(), gm.createData()
    return np.array(
        [pin.computeCollisions(scene.model, data, gm, gd, q, False) for q in scene.to_pinocchio(Q)]
    )


def test_broad_phase_equals_plain_loop(panda_pair):
    rng = np.random.default_rng(7)
    Q = rng.uniform(panda_pair.lower, panda_pair.upper, size=(3000, panda_pair.n_active))
    lab = CollisionLabeller(panda_pair, n_threads=2)
    got = lab.collided(Q)
    ref = _loop_labels(panda_pair, panda_pair.geom_model, Q)
    np.testing.assert_array_equal(got, ref)
    assert ref.sum() >= 10  # the comparison covers collided configurations


def test_arm_pair_restricts_to_that_pair():
    trio = load_scene("panda-trio")
    rng = np.random.default_rng(8)
    Q = rng.uniform(trio.lower, trio.upper, size=(1500, trio.n_active))
    full = CollisionLabeller(trio, n_threads=2).collided(Q)
    any_pair = np.zeros(len(Q), dtype=bool)
    for a, b in trio.arm_pairs:
        lab = CollisionLabeller(trio, n_threads=2, arm_pair=(trio.arms[a].name, b))
        assert len(lab.geom_model.collisionPairs) == len(trio.pair_collision_indices[(a, b)])
        got = lab.collided(Q)
        np.testing.assert_array_equal(got, _loop_labels(trio, lab.geom_model, Q))
        any_pair |= got
    np.testing.assert_array_equal(any_pair, full)
    assert len(trio.geom_model.collisionPairs) == len(trio.collision_pairs)  # scene untouched


def test_inflation_is_a_security_margin(rng):
    from multiarm_sca.sampling import FclLabeller

    scene = load_scene(DATA / "two_boxes_inflated.toml")  # inflation 0.05 m
    Q = rng.uniform(0.0, 0.6, size=(3000, 2))
    Q = Q[np.abs(Q.sum(axis=1) - 0.75) > 1e-6]
    expected = np.where(Q.sum(axis=1) >= 0.75, -1, 1)
    np.testing.assert_array_equal(CollisionLabeller(scene, n_threads=2).label(Q), expected)
    np.testing.assert_array_equal(FclLabeller(scene).label(Q[:500]), expected[:500])
    d = CollisionLabeller(scene, n_threads=1).distance(Q[:200])
    gap = 0.75 - Q[:200].sum(axis=1)
    np.testing.assert_allclose(d[gap > 0], gap[gap > 0], atol=1e-9)
