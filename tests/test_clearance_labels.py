"""Clearance labels: closed form, a plain computeDistances loop, python-fcl, the store."""

import json
import shutil

import fcl
import numpy as np
import pytest

from _dataset_helpers import BOXES
from multiarm_sca.sampling import (
    ClearanceLabeller,
    CollisionLabeller,
    DatasetError,
    NearSurfaceSampler,
    SamplingError,
    UniformSampler,
    generate_dataset,
    make_chunk,
    plain_clearance,
)
from multiarm_sca.sampling.fcl_labeller import build_fcl_geometry
from multiarm_sca.scene import load_scene


@pytest.fixture(scope="module")
def boxes():
    return load_scene(BOXES)


@pytest.fixture(scope="module")
def near_panda(panda_pair):
    """Near-surface panda-pair configurations (both sides of the boundary)."""
    _, q, label, _, _, clr = make_chunk(
        panda_pair, NearSurfaceSampler(sigma=0.05), 21, 0, 40, clearance_cap=0.2
    )
    return np.asarray(q, dtype=float), label, clr


def test_closed_form_on_two_boxes(boxes, rng):
    # cube face at x = −0.4 + x_a, sphere surface at 0.4 − x_b: clearance 0.8 − x_a − x_b,
    # also as minus the penetration depth in contact while the sphere's centre is less than
    # 0.1 m into the cube (deeper, the shortest way out is another face)
    Q = rng.uniform(boxes.lower, boxes.upper, size=(400, 2))
    Q = Q[Q.sum(axis=1) < 0.99][:200]
    c = ClearanceLabeller(boxes, cap=0.3).clearance(Q)
    np.testing.assert_allclose(c, np.minimum(0.8 - Q.sum(axis=1), 0.3), atol=1e-6)


def test_labels_equal_a_plain_compute_distances_loop(panda_pair, near_panda):
    Q, label, clr = near_panda
    Q = Q[:12]
    mine = ClearanceLabeller(panda_pair, cap=0.2).clearance(Q)
    ref = plain_clearance(panda_pair, Q, cap=0.2)
    free = ref > 0
    assert free.any() and (~free).any()
    np.testing.assert_allclose(mine[free], ref[free], rtol=0, atol=1e-9)
    assert np.all(mine[~free] <= 0)
    # what the store keeps is the same value in float32, and the sign is the label
    np.testing.assert_allclose(clr[:12], mine.astype(np.float32))
    assert np.array_equal(mine <= 0, label[:12] < 0)
    assert np.array_equal(mine <= 0, CollisionLabeller(panda_pair).collided(Q))


def test_labels_agree_with_python_fcl(panda_pair, near_panda):
    Q, _, _ = near_panda
    lab = ClearanceLabeller(panda_pair, cap=0.2)
    mine = lab.clearance(Q[:16])
    objs = [build_fcl_geometry(o.geometry)[0] for o in panda_pair.geom_model.geometryObjects]
    data = panda_pair.model.createData()
    gd = panda_pair.geom_model.createData()
    import pinocchio as pin

    checked = 0
    for q, c in zip(panda_pair.to_pinocchio(Q[:16]), mine, strict=True):
        if c <= 0:
            continue
        pin.updateGeometryPlacements(panda_pair.model, data, panda_pair.geom_model, gd, q)
        best = np.inf
        for i, j in panda_pair.collision_pairs:
            a = fcl.CollisionObject(
                objs[i], fcl.Transform(gd.oMg[i].rotation, gd.oMg[i].translation)
            )
            b = fcl.CollisionObject(
                objs[j], fcl.Transform(gd.oMg[j].rotation, gd.oMg[j].translation)
            )
            best = min(best, fcl.distance(a, b))
        assert abs(min(best, 0.2) - c) < 1e-5
        checked += 1
    assert checked >= 4


def test_arm_pair_and_cap_checks(panda_pair, near_panda):
    Q, _, _ = near_panda
    both = ClearanceLabeller(panda_pair, cap=0.2).clearance(Q[:5])
    pair = ClearanceLabeller(panda_pair, cap=0.2, arm_pair=("left", "right")).clearance(Q[:5])
    np.testing.assert_array_equal(both, pair)
    small = ClearanceLabeller(panda_pair, cap=0.01).clearance(Q[:5])
    np.testing.assert_array_equal(small, np.minimum(both, 0.01))
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(SamplingError, match="clearance cap"):
            ClearanceLabeller(panda_pair, cap=bad)


def _gen(scene, out, **kw):
    args = {"seed": 3, "workers": 1, "chunk_size": 100, "progress": False, "clearance": True}
    args.update(kw)
    return generate_dataset(scene, UniformSampler(), args.pop("n", 400), out, **args)


def test_store_round_trip_and_resume(boxes, tmp_path):
    ref = _gen(boxes, tmp_path / "ref.zarr", clearance_cap=0.25)
    assert ref.has_clearance and ref.clearance.dtype == np.float32
    assert ref.attrs["clearance_cap"] == 0.25 and "clearance (cap 0.25 m)" in ref.summary()
    shallow = ref.q.astype(float).sum(axis=1) < 0.99
    np.testing.assert_allclose(
        ref.clearance[shallow],
        np.minimum(0.8 - ref.q.astype(float).sum(axis=1), 0.25)[shallow],
        atol=1e-6,
    )
    assert np.array_equal(ref.clearance <= 0, ref.label < 0)
    part = tmp_path / "part.zarr"
    shutil.copytree(ref.path, part)
    meta = part / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["attributes"].update(complete=False, completed_chunks=[0, 3])
    for k in ("1", "2"):
        doc["attributes"]["chunk_stats"].pop(k)
    meta.write_text(json.dumps(doc))
    (part / "clearance" / "c" / "1").write_bytes(b"garbage")
    (part / "clearance" / "c" / "2").unlink()
    with pytest.raises(DatasetError, match=r"clearance cap 0\.25, not 0\.2"):
        _gen(boxes, part, resume=True)
    with pytest.raises(DatasetError, match="--clearance"):
        _gen(boxes, part, resume=True, clearance=False)
    back = _gen(boxes, part, resume=True, clearance_cap=0.25)
    np.testing.assert_array_equal(back.clearance, ref.clearance)
    np.testing.assert_array_equal(back.q, ref.q)
    # the same data whatever the workers
    two = _gen(boxes, tmp_path / "two.zarr", clearance_cap=0.25, workers=2)
    np.testing.assert_array_equal(two.clearance, ref.clearance)


def test_without_clearance_the_store_is_unchanged(boxes, tmp_path):
    ds = _gen(boxes, tmp_path / "d.zarr", clearance=False, n=50)
    assert not ds.has_clearance and ds.clearance is None and "clearance" not in ds.attrs
    with pytest.raises(SamplingError, match="needs --clearance"):
        _gen(boxes, tmp_path / "e.zarr", clearance=False, clearance_cap=0.1)


def test_near_surface_sampler_concentrates_near_contact(panda_pair, near_panda):
    Q, label, clr = near_panda
    assert Q.shape == (40, panda_pair.n_active) and (label < 0).any() and (label > 0).any()
    assert np.median(np.abs(clr)) < 0.05  # uniform draws: almost all at the 0.2 m cap
    for bad in ({"sigma": 0.0}, {"per_point": 0}, {"tol": -1.0}):
        with pytest.raises(SamplingError):
            NearSurfaceSampler(**bad)
