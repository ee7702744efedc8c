"""Export of fitted models to the runtime model file: round trip and file-level errors."""

import json
import zipfile

import numpy as np
import pytest

from _learning_helpers import balanced_4k  # noqa: F401 (fixture)
from multiarm_sca.learning import BudgetedSVC
from multiarm_sca.learning.baseline import SubsampleSVC
from multiarm_sca.learning.data import (
    DataRequest,
    compute_features,
    load_pair_data,
    resolve_pair,
)
from multiarm_sca.learning.errors import LearningError, TrainingDataError
from multiarm_sca.learning.export import export_model
from multiarm_sca.runtime import load_model
from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.model_file import model_checksum, read_model_file
from multiarm_sca.scene import load_scene


@pytest.fixture(scope="module")
def pair_data(balanced_4k):  # noqa: F811
    return load_pair_data(balanced_4k, request=DataRequest(columns="points", with_q=True))


@pytest.fixture(scope="module")
def fitted(pair_data):
    est = BudgetedSVC(budget=80, gamma=0.03, C=10.0, n_init=1500, random_state=0)
    return est.fit(pair_data.X, pair_data.y)


def test_loaded_model_gamma_equals_estimator(fitted, pair_data, tmp_path, rng):
    scene = pair_data.scene
    path = export_model(tmp_path / "m.npz", fitted, scene, pair_data.arms, offset=0.25)
    model = load_model(path, scene)  # float64 (the default): exact
    Q = np.concatenate([pair_data.q[:300], rng.uniform(scene.lower, scene.upper, (300, 14))])
    expected = 1.0 + fitted.decision_function(scene.features(Q)) - 0.25
    np.testing.assert_allclose(model.gamma_batch(Q), expected, rtol=0, atol=1e-9)
    g, _ = model.gamma_and_grad(Q[0])
    assert abs(g - expected[0]) < 1e-9
    fast = load_model(path, scene, precision="float32")  # single evaluations, batches float64
    np.testing.assert_array_equal(fast.gamma_batch(Q[:20]), model.gamma_batch(Q[:20]))
    np.testing.assert_allclose([fast.gamma(q) for q in Q[:20]], expected[:20], atol=1e-5)
    meta = read_model_file(path).metadata
    assert meta["feature_spec"] == scene.feature_spec()
    assert meta["training"]["budget"] == 80


def test_distance_input_model_round_trips_to_1e9(balanced_4k, tmp_path, rng):  # noqa: F811
    """ψ = key points + inter-arm distances: the runtime computes the distances itself from q
    and gives the estimator's Γ to 1e-9, with a gradient that matches finite differences."""
    data = load_pair_data(balanced_4k, request=DataRequest(with_q=True))
    scene = data.scene
    assert data.X.shape[1] == 36 + 36 and data.distance_pairs.shape == (36, 2)
    est = BudgetedSVC(budget=80, gamma=0.015, C=10.0, n_init=1500, random_state=0)
    est.fit(data.X, data.y)
    path = export_model(
        tmp_path / "d.npz", est, scene, data.arms, offset=0.1, distance_pairs=data.distance_pairs
    )
    model = load_model(path, scene)
    np.testing.assert_array_equal(model.distance_pairs, scene.distance_pairs(["left", "right"]))
    Q = np.concatenate([data.q[:200], rng.uniform(scene.lower, scene.upper, (200, 14))])
    F = scene.features(Q)
    X = np.hstack(
        [
            F,
            np.linalg.norm(
                F[:, :18].reshape(-1, 6, 1, 3) - F[:, 18:].reshape(-1, 1, 6, 3), axis=-1
            ).reshape(-1, 36),
        ]
    )
    expected = 1.0 + est.decision_function(X) - 0.1
    np.testing.assert_allclose(model.gamma_batch(Q), expected, rtol=0, atol=1e-9)
    q = Q[0]
    value, grad = model.gamma_and_grad(q)
    assert abs(value - expected[0]) < 1e-9
    eps = 1e-6
    fd = [(model.gamma(q + eps * e) - model.gamma(q - eps * e)) / (2 * eps) for e in np.eye(14)]
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-5 * max(1.0, np.abs(fd).max()))
    v32, g32 = model.gamma_and_grad(q, precision="float32")  # close to float64
    assert abs(v32 - value) < 1e-5
    np.testing.assert_allclose(g32, grad, rtol=0, atol=1e-4 * np.abs(grad).max())
    with pytest.raises(LearningError, match=r"72 features.*36 key-point columns"):
        export_model(tmp_path / "x.npz", est, scene, data.arms)  # the pairs are needed


def test_baseline_svc_exports_like_libsvm(pair_data, tmp_path):
    from sklearn.svm import SVC

    svc = SubsampleSVC(max_samples=1000, gamma=0.03, C=10.0, random_state=0)
    svc.fit(pair_data.X, pair_data.y)
    assert svc.n_train_ == 1000
    ref = SVC(gamma=0.03, C=10.0).fit(
        (
            pair_data.X[np.sort(np.random.RandomState(0).choice(4000, 1000, replace=False))]
            - svc.mean_
        )
        / svc.scale_,
        pair_data.y[np.sort(np.random.RandomState(0).choice(4000, 1000, replace=False))],
    )
    Xs = (pair_data.X[:200] - svc.mean_) / svc.scale_
    np.testing.assert_allclose(
        svc.decision_function(pair_data.X[:200]), ref.decision_function(Xs), atol=1e-6
    )
    path = export_model(tmp_path / "svc.npz", svc, pair_data.scene, pair_data.arms)
    model = load_model(path, pair_data.scene)
    Q = pair_data.q[:100]
    expected = 1.0 + svc.decision_function(pair_data.scene.features(Q))
    np.testing.assert_allclose(model.gamma_batch(Q), expected, rtol=0, atol=1e-9)


def test_other_scene_is_refused(fitted, pair_data, tmp_path):
    path = export_model(tmp_path / "m.npz", fitted, pair_data.scene, pair_data.arms)
    with pytest.raises(ModelFormatError, match="fingerprint"):
        load_model(path, load_scene("baxter"))


def test_truncated_file_is_refused(fitted, pair_data, tmp_path):
    path = export_model(tmp_path / "m.npz", fitted, pair_data.scene, pair_data.arms)
    raw = path.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelFormatError, match=r"cut\.npz"):
        load_model(cut, pair_data.scene)


def _rewrite(src, dst, change, fix_checksum):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    if fix_checksum:
        arrays["checksum"] = np.array(model_checksum(arrays))
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays)


def test_edited_file_is_refused(fitted, pair_data, tmp_path):
    path = export_model(tmp_path / "m.npz", fitted, pair_data.scene, pair_data.arms)

    def bump(a):
        a["coef"] = a["coef"].copy()
        a["coef"][3] += 1e-6

    _rewrite(path, tmp_path / "e.npz", bump, fix_checksum=False)
    with pytest.raises(ModelFormatError, match="checksum"):
        load_model(tmp_path / "e.npz", pair_data.scene)


def test_wrong_version_is_refused(fitted, pair_data, tmp_path):
    path = export_model(tmp_path / "m.npz", fitted, pair_data.scene, pair_data.arms)

    def v5(a):
        a["format_version"] = np.array(5, dtype=np.int64)

    _rewrite(path, tmp_path / "v5.npz", v5, fix_checksum=True)
    with pytest.raises(ModelFormatError, match="version 5"):
        load_model(tmp_path / "v5.npz", pair_data.scene)
    assert zipfile.is_zipfile(tmp_path / "v5.npz")


def test_export_checks_classes_and_features(pair_data, tmp_path):
    est = BudgetedSVC(budget=10, n_init=200, random_state=0)
    est.fit(pair_data.X[:400], np.where(pair_data.y[:400] > 0, "free", "hit"))
    with pytest.raises(LearningError, match="classes"):
        export_model(tmp_path / "x.npz", est, pair_data.scene, pair_data.arms)
    est.fit(pair_data.X[:400, :30], pair_data.y[:400])
    with pytest.raises(LearningError, match=r"30 features.* 36 key-point columns"):
        export_model(tmp_path / "x.npz", est, pair_data.scene, pair_data.arms)


def test_pair_resolution_for_three_arms():
    trio = load_scene("panda-trio")
    assert resolve_pair(trio, ["c", "a"], [0, 2]) == (0, 2)
    assert resolve_pair(trio, None, [1, 2]) == (1, 2)
    with pytest.raises(TrainingDataError, match="labels are for arm pair a,c"):
        resolve_pair(trio, ["a", "b"], [0, 2])
    with pytest.raises(TrainingDataError, match="all arm pairs"):
        resolve_pair(trio, ["a", "b"], None)
    with pytest.raises(TrainingDataError, match="3 arms"):
        resolve_pair(trio, None, None)
    assert list(trio.feature_columns([0, 2])) != list(range(trio.n_features))


def test_parallel_features_equal_scene_features(panda_pair, rng, monkeypatch):
    import multiarm_sca.learning.data as data

    monkeypatch.setattr(data, "FEATURE_TASK_ROWS", 150)
    Q = rng.uniform(panda_pair.lower, panda_pair.upper, (400, 14))
    F = compute_features(panda_pair, Q, n_jobs=2)
    np.testing.assert_allclose(F, panda_pair.features(Q), rtol=0, atol=1e-6)
    assert json.dumps(panda_pair.feature_spec())
