"""Model file format v1: round trip, exact keys and checksum, and every validation error."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from _runtime_helpers import synthetic_model_file
from multiarm_sca.runtime import ModelFormatError, read_model_file, save_model
from multiarm_sca.runtime.model_file import KEYS, model_checksum


@pytest.fixture
def mf(panda_pair, rng):
    return synthetic_model_file(panda_pair, rng, n_sv=30)


def _raw(path):
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _rewrite(path, arrays, fix_checksum=True):
    arrays = dict(arrays)
    if fix_checksum:
        arrays["checksum"] = np.array(model_checksum(arrays))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def test_round_trip_exact(tmp_path, mf):
    path = save_model(tmp_path / "m.npz", mf)
    back = read_model_file(path)
    for name in ("support_vectors", "coef", "feature_mean", "feature_scale", "feature_columns"):
        np.testing.assert_array_equal(getattr(back, name), getattr(mf, name))
    assert (back.rbf_gamma, back.bias, back.offset) == (mf.rbf_gamma, mf.bias, mf.offset)
    assert back.arms == ("left", "right")
    assert back.scene_fingerprint == mf.scene_fingerprint
    assert back.metadata == json.loads(json.dumps(mf.metadata))
    assert back.format_version == 4 and back.n_support == 30 and back.n_features == 36
    assert back.proximity_length == 0.0
    assert back.distance_pairs.shape == (0, 2)


def test_version_1_files_are_read_as_key_points_only(tmp_path, mf):
    path = save_model(tmp_path / "m.npz", mf)
    raw = _raw(path)
    raw.pop("distance_pairs")
    raw.pop("kind")
    raw.pop("proximity_length")
    raw["format_version"] = np.array(1, dtype=np.int64)
    _rewrite(path, raw, fix_checksum=True)
    back = read_model_file(path)
    assert back.format_version == 1 and back.distance_pairs.shape == (0, 2)
    np.testing.assert_array_equal(back.support_vectors, mf.support_vectors)
    raw["distance_pairs"] = np.zeros((0, 2), np.int64)  # a v1 file has no such key
    _rewrite(path, raw, fix_checksum=True)
    with pytest.raises(ModelFormatError, match=r"unexpected key.*distance_pairs"):
        read_model_file(path)


def test_version_2_files_without_a_kind_are_read_as_gamma_models(tmp_path, mf):
    path = save_model(tmp_path / "m.npz", mf)
    raw = _raw(path)
    raw.pop("kind")
    raw.pop("proximity_length")
    raw["format_version"] = np.array(2, dtype=np.int64)
    _rewrite(path, raw, fix_checksum=True)
    back = read_model_file(path)
    assert back.format_version == 2
    np.testing.assert_array_equal(back.coef, mf.coef)
    raw["kind"] = np.array("gamma")  # a v2 file has no such key
    _rewrite(path, raw, fix_checksum=True)
    with pytest.raises(ModelFormatError, match=r"unexpected key.*kind"):
        read_model_file(path)


def test_version_3_files_are_read_without_a_proximity_length(tmp_path, mf):
    path = save_model(tmp_path / "m.npz", mf)
    raw = _raw(path)
    raw.pop("proximity_length")
    raw["format_version"] = np.array(3, dtype=np.int64)
    _rewrite(path, raw, fix_checksum=True)
    back = read_model_file(path)
    assert back.format_version == 3 and back.proximity_length == 0.0
    np.testing.assert_array_equal(back.coef, mf.coef)


def test_distance_pairs_must_match_the_feature_count(tmp_path, mf):
    pairs = np.array([[0, 6], [1, 7]], dtype=np.int64)
    mf.distance_pairs = pairs
    with pytest.raises(ModelFormatError, match=r"make 38 features, the support vectors have 36"):
        save_model(tmp_path / "m.npz", mf)
    mf.support_vectors = np.hstack([mf.support_vectors, np.ones((30, 2))])
    mf.feature_mean = np.append(mf.feature_mean, [0.5, 0.5])
    mf.feature_scale = np.append(mf.feature_scale, [1.0, 1.0])
    back = read_model_file(save_model(tmp_path / "m.npz", mf))
    np.testing.assert_array_equal(back.distance_pairs, pairs)
    for bad, message in (([[0, 12], [1, 7]], "outside 0…11"), ([[3, 3], [1, 7]], "itself")):
        mf.distance_pairs = np.array(bad, dtype=np.int64)
        with pytest.raises(ModelFormatError, match=message):
            save_model(tmp_path / "m.npz", mf)


def test_stored_keys_dtypes_and_checksum_follow_the_spec(tmp_path, mf):
    path = save_model(tmp_path / "m.npz", mf)
    raw = _raw(path)
    assert sorted(raw) == sorted(KEYS)
    assert str(raw["format"]) == "multiarm-sca-gamma"
    assert raw["format_version"].dtype == np.int64 and int(raw["format_version"]) == 4
    assert str(raw["kind"]) == "gamma"
    assert raw["distance_pairs"].dtype == np.int64 and raw["distance_pairs"].shape == (0, 2)
    assert raw["support_vectors"].dtype == np.float64
    assert raw["feature_columns"].dtype == np.int64
    assert raw["arms"].tolist() == ["left", "right"]
    # independent re-implementation of the checksum rule of MODEL_FORMAT
    h = hashlib.sha256()
    for name in sorted(k for k in raw if k != "checksum"):
        a = raw[name]
        h.update(name.encode() + a.tobytes() + str(a.dtype).encode() + str(a.shape).encode())
    assert str(raw["checksum"]) == h.hexdigest()


def test_metadata_with_numpy_values_is_serialised(tmp_path, mf):
    mf.metadata = {"metrics": {"accuracy": np.float64(0.99), "n": np.int64(3)}, "v": np.ones(2)}
    back = read_model_file(save_model(tmp_path / "m.npz", mf))
    assert back.metadata == {"metrics": {"accuracy": 0.99, "n": 3}, "v": [1.0, 1.0]}


def test_corrupted_content_fails_the_checksum(tmp_path, mf):
    path = save_model(tmp_path / "m.npz", mf)
    raw = _raw(path)
    raw["coef"] = raw["coef"] + 1e-12
    _rewrite(path, raw, fix_checksum=False)
    with pytest.raises(ModelFormatError, match=r"model file m\.npz: checksum mismatch"):
        read_model_file(path)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda a: a.pop("coef"), "missing key"),
        (lambda a: a.update(extra=np.zeros(2)), "unexpected key"),
        (lambda a: a.update(format=np.array("other")), "format is 'other'"),
        (lambda a: a.update(format_version=np.array(5, dtype=np.int64)), "format version 5"),
        (lambda a: a.update(kind=np.array("other")), "unknown model kind 'other'"),
        (lambda a: a.update(coef=a["coef"].astype(np.float32)), "'coef' has dtype float32"),
        (lambda a: a.update(coef=a["coef"][:-1]), "'coef' has shape"),
        (lambda a: a.update(feature_mean=a["feature_mean"][:-1]), "'feature_mean' has shape"),
        (lambda a: a.update(bias=np.array(np.nan)), "'bias' contains non-finite"),
        (lambda a: a["support_vectors"].__setitem__((0, 0), np.inf), "non-finite"),
        (lambda a: a["feature_scale"].__setitem__(3, 0.0), "'feature_scale' must be > 0"),
        (lambda a: a.update(rbf_gamma=np.array(-1.0)), "'rbf_gamma' must be > 0"),
        (lambda a: a.update(offset=np.array(-0.1)), "'offset' must be ≥ 0"),
        (lambda a: a.update(arms=np.array(["left", "left"])), "two different arms"),
        (lambda a: a["feature_columns"].__setitem__(1, 0), "distinct"),
        (lambda a: a.update(metadata=np.array("{bad")), "not valid JSON"),
        (lambda a: a.update(support_vectors=np.zeros((0, 36))), "at least one"),
    ],
)
def test_malformed_files_raise_a_clear_error(tmp_path, mf, edit, message):
    path = save_model(tmp_path / "m.npz", mf)
    raw = _raw(path)
    edit(raw)
    _rewrite(path, raw)
    with pytest.raises(ModelFormatError, match=message) as info:
        read_model_file(path)
    assert str(info.value).startswith("model file m.npz: ")
    assert info.value.path == path


def test_unreadable_files(tmp_path, mf):
    with pytest.raises(ModelFormatError, match="no such file"):
        read_model_file(tmp_path / "absent.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ModelFormatError, match=r"not an \.npz archive"):
        read_model_file(tmp_path / "text.npz")
    np.save(tmp_path / "single.npy", np.zeros(3))
    with pytest.raises(ModelFormatError, match=r"not an \.npz archive"):
        read_model_file(tmp_path / "single.npy")
    path = save_model(tmp_path / "m.npz", mf)
    raw = _raw(path)
    raw["metadata"] = np.array([{"a": 1}], dtype=object)
    np.savez(path, **raw)
    with pytest.raises(ModelFormatError, match="without pickle"):
        read_model_file(path)


def test_writer_validates_and_leaves_no_file(tmp_path, mf):
    mf.coef = mf.coef.copy()
    mf.coef[0] = np.nan
    with pytest.raises(ModelFormatError, match="'coef' contains non-finite"):
        save_model(tmp_path / "m.npz", mf)
    assert list(tmp_path.iterdir()) == []
    mf.coef[0] = 1.0
    mf.metadata = {"x": object()}
    with pytest.raises(ModelFormatError, match="not JSON serialisable"):
        save_model(tmp_path / "m.npz", mf)
