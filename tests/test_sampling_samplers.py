"""Samplers: reproducibility per chunk, class ratios, boundary pairs, float32 exactness."""

import numpy as np
import pytest

from _dataset_helpers import BOXES
from multiarm_sca.sampling import (
    BalancedSampler,
    BoundarySampler,
    CollisionLabeller,
    SamplingError,
    UniformSampler,
    bisect_boundary,
    chunk_rng,
    make_chunk,
    make_sampler,
)
from multiarm_sca.sampling.sampler import float32_limits
from multiarm_sca.scene import load_scene


@pytest.fixture(scope="module")
def boxes():
    return load_scene(BOXES)


def test_chunk_rng_is_the_spawned_child():
    children = np.random.SeedSequence(42).spawn(4)
    for k in range(4):
        a = np.random.default_rng(children[k]).random(5)
        np.testing.assert_array_equal(chunk_rng(42, k).random(5), a)
    assert not np.array_equal(chunk_rng(42, 0).random(5), chunk_rng(42, 1).random(5))


@pytest.mark.parametrize("name", ["uniform", "balanced", "boundary"])
def test_chunks_are_reproducible_and_exactly_labelled(boxes, name):
    sampler = make_sampler(name)
    a = make_chunk(boxes, sampler, 7, 3, 501, features=True)
    b = make_chunk(boxes, sampler, 7, 3, 501, features=True)
    for x, y in zip(a[1:4], b[1:4], strict=True):
        np.testing.assert_array_equal(x, y)
    k, q, label, feats, (seen, seen_c) = a
    assert k == 3 and q.dtype == np.float32 and label.dtype == np.int8 and q.shape == (501, 2)
    q64 = q.astype(float)
    boxes.check_batch(q64)  # float32 rounding stays inside the limits
    # stored labels are the closed-form labels of the stored (float32) configurations
    np.testing.assert_array_equal(label, np.where(q64.sum(axis=1) >= 0.8, -1, 1))
    np.testing.assert_allclose(feats, boxes.features(q64), atol=1e-6)
    # base rate: P(x_a + x_b >= 0.8) for x ~ U[0, 0.6]^2 is 0.4^2 / 2 / 0.36 = 2/9
    assert seen >= 501 and abs(seen_c / seen - 2 / 9) < 5 * np.sqrt(2 / 9 * 7 / 9 / seen)


def test_balanced_ratio(boxes):
    _, _, label, _, _ = make_chunk(boxes, BalancedSampler(ratio=0.3), 1, 0, 1000)
    assert (label == -1).sum() == 300
    assert 0 < (label[:500] == -1).sum() < 300  # shuffled, not sorted by class
    with pytest.raises(SamplingError):
        BalancedSampler(ratio=1.5)


def test_boundary_pairs_straddle_the_closed_form_boundary(boxes):
    _, q, label, _, _ = make_chunk(boxes, BoundarySampler(tol=1e-4), 2, 0, 400)
    free, col = q[0::2].astype(float), q[1::2].astype(float)
    np.testing.assert_array_equal(label[0::2], 1)
    np.testing.assert_array_equal(label[1::2], -1)
    assert np.all(np.linalg.norm(col - free, axis=1) <= 1e-4)
    assert np.all(free.sum(1) < 0.8) and np.all(col.sum(1) >= 0.8)
    assert np.all(np.abs(q.astype(float).sum(axis=1) - 0.8) <= 1.5e-4)


def test_bisect_counts_and_invariant(boxes):
    lab = CollisionLabeller(boxes, n_threads=1)
    free = np.array([[0.0, 0.0], [0.1, 0.2]])
    col = np.array([[0.6, 0.6], [0.5, 0.5]])
    lo, hi, n_lab = bisect_boundary(lab, free, col, 1e-3, float32_limits(boxes))
    np.testing.assert_array_equal(lab.label(lo), [1, 1])
    np.testing.assert_array_equal(lab.label(hi), [-1, -1])
    # lengths 0.849 and 0.5 halve to <= 1e-3 after 10 and 9 midpoints (0.5 / 2^9 < 1e-3)
    assert n_lab == 19


def test_uniform_panda_pair_base_rate(panda_pair):
    _, q, label, _, (seen, seen_c) = make_chunk(panda_pair, UniformSampler(), 0, 0, 20000)
    assert seen == 20000 and seen_c == (label == -1).sum()
    assert 0.005 < seen_c / seen < 0.02  # about 1 % of uniform panda-pair configurations collide
    panda_pair.check_batch(q.astype(float))


def test_unknown_sampler():
    with pytest.raises(SamplingError, match="unknown sampler"):
        make_sampler("sobol")
    with pytest.raises(SamplingError, match="bad settings"):
        make_sampler("uniform", ratio=0.5)
