"""python-fcl cross-check labeller against the default coal labeller."""

import numpy as np
import pytest

from _dataset_helpers import BOXES
from multiarm_sca.sampling import BoundarySampler, CollisionLabeller, FclLabeller, make_chunk
from multiarm_sca.scene import load_scene


def test_fcl_closed_form_boxes(rng):
    scene = load_scene(BOXES)
    Q = rng.uniform(0.0, 0.6, size=(2000, 2))
    Q = Q[np.abs(Q.sum(axis=1) - 0.8) > 1e-6]
    np.testing.assert_array_equal(FclLabeller(scene).label(Q), np.where(Q.sum(1) >= 0.8, -1, 1))


def test_fcl_agrees_with_coal_on_uniform_panda_pair(panda_pair):
    rng = np.random.default_rng(2024)
    Q = rng.uniform(panda_pair.lower, panda_pair.upper, size=(5000, panda_pair.n_active))
    coal_labels = CollisionLabeller(panda_pair, n_threads=2).label(Q)
    fcl_labels = FclLabeller(panda_pair).label(Q)
    assert (coal_labels == -1).sum() >= 20
    assert (coal_labels == fcl_labels).mean() >= 0.999


def test_fcl_agrees_with_coal_near_the_boundary(panda_pair):
    # 1000 configurations within 1e-3 rad of the boundary: the hardest case for agreement
    _, q, label, _, _ = make_chunk(panda_pair, BoundarySampler(tol=1e-3), 3, 0, 1000, n_threads=2)
    agree = FclLabeller(panda_pair).label(q.astype(float)) == label
    assert agree.mean() >= 0.99


def test_fcl_arm_pair(panda_pair):
    assert FclLabeller(panda_pair, arm_pair=("left", "right"))._pi.size == 289
    with pytest.raises(Exception, match="no arm"):
        FclLabeller(panda_pair, arm_pair=("left", "middle"))
