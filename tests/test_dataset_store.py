"""Dataset store: layout, reading, worker-count independence, resume and its refusals."""

import json
import shutil

import numpy as np
import pytest

from _dataset_helpers import BOXES, assert_same_dataset, tree_snapshot
from multiarm_sca.sampling import (
    BalancedSampler,
    DatasetError,
    SamplingError,
    UniformSampler,
    generate_dataset,
    open_dataset,
)
from multiarm_sca.sampling.store import FORMAT
from multiarm_sca.scene import SceneError, load_scene


@pytest.fixture(scope="module")
def boxes():
    return load_scene(BOXES)


def _gen(scene, out, **kw):
    args = {"seed": 5, "workers": 1, "chunk_size": 300, "features": True, "progress": False}
    args.update(kw)
    sampler = args.pop("sampler", BalancedSampler(ratio=0.5))
    return generate_dataset(scene, sampler, args.pop("n", 1000), out, **args)


def test_layout_and_reading(boxes, tmp_path):
    ds = _gen(boxes, tmp_path / "d.zarr")
    assert ds.n == 1000 and ds.complete and ds.scene_fingerprint == boxes.fingerprint
    assert ds.q.dtype == np.float32 and ds.q.shape == (1000, 2)
    assert ds.label.dtype == np.int8 and (ds.label == -1).sum() == 150 + 150 + 150 + 50
    assert ds.features.shape == (1000, boxes.n_features)
    a = ds.attrs
    assert a["format"] == FORMAT and a["sampler"] == "balanced"
    assert a["sampler_settings"] == {"ratio": 0.5} and a["seed"] == 5
    assert a["n_chunks"] == 4 and a["completed_chunks"] == [0, 1, 2, 3]
    assert abs(a["base_collision_rate"] - 2 / 9) < 0.05 and a["n_seen"] >= 1000
    assert {"numpy", "pin", "coal", "zarr"} <= set(a["versions"])
    blocks = list(ds.iter_chunks(256))
    assert [len(b[0]) for b in blocks] == [256, 256, 256, 232]
    np.testing.assert_array_equal(np.concatenate([b[0] for b in blocks]), ds.q)
    np.testing.assert_array_equal(np.concatenate([b[1] for b in blocks]), ds.label)
    np.testing.assert_array_equal(np.concatenate([b[2] for b in blocks]), ds.features)
    assert len(list(ds.iter_chunks())) == 4
    ds.check_scene(boxes)
    assert "collided 500 (0.5000)" in ds.summary()


def test_same_data_whatever_the_workers(boxes, tmp_path):
    _gen(boxes, tmp_path / "one.zarr", workers=1)
    _gen(boxes, tmp_path / "two.zarr", workers=2)
    assert_same_dataset(tmp_path / "one.zarr", tmp_path / "two.zarr")


def test_no_features(boxes, tmp_path):
    ds = _gen(boxes, tmp_path / "d.zarr", features=False, sampler=UniformSampler(), n=10)
    assert ds.features is None and all(f is None for _, _, f in ds.iter_chunks(4))


def test_incomplete_is_refused_then_resumed(boxes, tmp_path):
    ref = tmp_path / "ref.zarr"
    _gen(boxes, ref)
    part = tmp_path / "part.zarr"
    shutil.copytree(ref, part)
    meta = part / "zarr.json"
    doc = json.loads(meta.read_text())
    # as if killed after chunks 0 and 2: chunk 1 half-written with garbage, chunk 3 never
    doc["attributes"].update(complete=False, completed_chunks=[0, 2])
    for k in ("1", "3"):
        doc["attributes"]["chunk_stats"].pop(k)
    meta.write_text(json.dumps(doc))
    (part / "label" / "c" / "3").unlink()
    (part / "q" / "c" / "1" / "0").write_bytes(b"garbage")
    with pytest.raises(DatasetError, match=r"incomplete \(2 of 4 chunks\)"):
        open_dataset(part)
    assert "INCOMPLETE (2/4" in open_dataset(part, allow_incomplete=True).summary()
    _gen(boxes, part, resume=True)
    assert_same_dataset(ref, part)


def test_resume_refuses_other_scene_sampler_seed(boxes, panda_pair, tmp_path):
    out = tmp_path / "d.zarr"
    _gen(boxes, out)
    before = tree_snapshot(out)
    cases = [
        ({"seed": 6}, "seed 5, not 6"),
        ({"sampler": UniformSampler()}, "sampler balanced, not uniform"),
        ({"sampler": BalancedSampler(ratio=0.3)}, "sampler settings"),
        ({"n": 999}, "size n"),
    ]
    for kw, msg in cases:
        with pytest.raises(DatasetError, match=msg):
            _gen(boxes, out, resume=True, **kw)
    with pytest.raises(DatasetError, match="scene 'two-boxes'"):
        _gen(panda_pair, out, resume=True)
    with pytest.raises(DatasetError, match="already exists"):
        _gen(boxes, out)
    assert tree_snapshot(out) == before
    _gen(boxes, out, resume=True)  # complete already: nothing to do, nothing changed
    assert tree_snapshot(out) == before


def test_open_rejects_foreign_and_corrupted(boxes, tmp_path):
    import zarr

    with pytest.raises(DatasetError, match="does not exist"):
        open_dataset(tmp_path / "nope.zarr")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="not a zarr dataset"):
        open_dataset(tmp_path / "empty")
    zarr.open_group(str(tmp_path / "other.zarr"), mode="w", attributes={"x": 1})
    with pytest.raises(DatasetError, match="not a multiarm-sca dataset"):
        open_dataset(tmp_path / "other.zarr")
    out = tmp_path / "d.zarr"
    _gen(boxes, out, n=10)
    shutil.rmtree(out / "label")
    with pytest.raises(DatasetError, match="array 'label' is missing"):
        open_dataset(out)


def test_bad_arguments(boxes, tmp_path):
    for n in (0, -3):
        with pytest.raises(SamplingError, match="positive"):
            _gen(boxes, tmp_path / "x.zarr", n=n)
    with pytest.raises(SceneError, match="two different arms"):
        _gen(boxes, tmp_path / "x.zarr", arm_pair=("a", "a"))
    assert not (tmp_path / "x.zarr").exists()


def test_dataset_error_pickles():
    import pickle

    err = pickle.loads(pickle.dumps(DatasetError("/x/y.zarr", "broken")))
    assert isinstance(err, DatasetError) and str(err) == "dataset /x/y.zarr: broken"
    assert err.reason == "broken"
