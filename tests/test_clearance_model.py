"""The learned clearance d̂: exact gradient, export round trip, calibration, refusals."""

import zipfile

import numpy as np
import pytest

from _dataset_helpers import BOXES
from _learning_helpers import fit_small_clearance, near_surface_clearance
from multiarm_sca.learning.clearance import (
    calibration_offset,
    clearance_metrics,
)
from multiarm_sca.runtime import (
    ClearanceModel,
    ModelFile,
    ModelFormatError,
    load_clearance_model,
    load_model,
    read_any_model_file,
    read_model_file,
    save_model,
)
from multiarm_sca.runtime.model_file import model_checksum
from multiarm_sca.scene import JointVectorError, load_scene


@pytest.fixture(scope="module")
def data(panda_pair):
    return near_surface_clearance(panda_pair, 31, 240)


@pytest.fixture(scope="module")
def fitted(panda_pair, data):
    return fit_small_clearance(panda_pair, data[0])


@pytest.fixture
def model(panda_pair, fitted):
    return ClearanceModel.from_model_file(panda_pair, fitted.model_file)


def test_gradient_matches_finite_differences(panda_pair, model, data):
    Q, _ = data
    checked = 0
    h = 1e-6
    for q in Q[:40]:
        v, g = model.clearance_and_grad(q)
        assert v == model.clearance(q)
        if v >= model.cap:
            np.testing.assert_array_equal(g, 0.0)
            continue
        E = np.eye(panda_pair.n_active) * h
        lo, hi = panda_pair.lower, panda_pair.upper
        fd = np.array(
            [
                (model.clearance(np.minimum(q + e, hi)) - model.clearance(np.maximum(q - e, lo)))
                / (np.minimum(q + e, hi) - np.maximum(q - e, lo))[k]
                for k, e in enumerate(E)
            ]
        )
        # a hard minimum over pairs: skip the rare configurations where the step changes
        # the minimising pair or the clamping of a closest point
        if np.abs(g - fd).max() < 1e-5 * max(1.0, np.abs(g).max()):
            checked += 1
    assert checked >= 25


def test_values_are_capped_and_batch_equals_single(model, data):
    Q, _ = data
    batch = model.clearance_batch(Q[:30])
    np.testing.assert_array_equal(batch, [model.clearance(q) for q in Q[:30]])
    assert np.all(batch <= model.cap)
    with pytest.raises(JointVectorError):
        model.clearance(np.full(3, 0.0))


def test_fitted_model_is_better_than_its_capsules(model, fitted, data, panda_pair):
    Q, clr = data
    pred = model.clearance_batch(Q[:200])
    m = clearance_metrics(pred, clr[:200], 0.01)
    capsule_only = fitted.model_file.weights.copy()
    mf = fitted.model_file
    mf0 = type(mf)(
        **{
            **mf.__dict__,
            "weights": np.zeros_like(capsule_only),
            "residual_bounds": np.zeros_like(mf.residual_bounds),
            "hull_points": None,
            "search_cones": None,
            "support_bounds": None,
            "calibration_knots": None,
        }
    )
    m0 = clearance_metrics(
        ClearanceModel(panda_pair, mf0).clearance_batch(Q[:200]), clr[:200], 0.01
    )
    assert m["near_clearance_mae_mm"] < 0.5 * m0["near_clearance_mae_mm"]


def test_export_round_trip(tmp_path, panda_pair, fitted, data):
    Q, _ = data
    path = save_model(tmp_path / "c.npz", fitted.model_file)
    back = read_any_model_file(path)
    assert back.format_version == 3 and back.n_pairs == fitted.model_file.n_pairs
    for name in ("centres", "weights", "pairs", "body_segments", "input_scale"):
        np.testing.assert_array_equal(getattr(back, name), getattr(fitted.model_file, name))
    loaded = load_model(path, panda_pair)
    assert isinstance(loaded, ClearanceModel) and loaded.kind == "clearance"
    direct = ClearanceModel(panda_pair, fitted.model_file)
    np.testing.assert_array_equal(loaded.clearance_batch(Q[:10]), direct.clearance_batch(Q[:10]))
    assert isinstance(load_clearance_model(path, panda_pair), ClearanceModel)
    with pytest.raises(ModelFormatError, match="clearance model, not a Γ model"):
        read_model_file(path)
    with pytest.raises(ModelFormatError, match="does not match scene"):
        load_model(path, load_scene(BOXES))


def test_a_gamma_file_is_not_a_clearance_model(tmp_path, panda_pair):
    cols = panda_pair.feature_columns(["left", "right"])
    mf = ModelFile(
        support_vectors=np.ones((2, len(cols))),
        coef=np.ones(2),
        rbf_gamma=0.5,
        bias=0.0,
        offset=0.0,
        feature_mean=np.zeros(len(cols)),
        feature_scale=np.ones(len(cols)),
        feature_columns=cols,
        arms=("left", "right"),
        scene_fingerprint=panda_pair.fingerprint,
        metadata={"feature_spec": panda_pair.feature_spec()},
    )
    path = save_model(tmp_path / "g.npz", mf)
    assert load_model(path, panda_pair).kind == "gamma"
    with pytest.raises(ModelFormatError, match="is a Γ model"):
        load_clearance_model(path, panda_pair)


def test_calibration_offset_property():
    rng = np.random.default_rng(0)
    for _ in range(20):
        true = rng.uniform(-0.03, 0.08, 3000)
        pred = true + rng.normal(0.0, rng.uniform(0.002, 0.02), 3000)
        off = calibration_offset(pred, true, 0.01, 0.001)
        assert off >= 0.0
        kept = pred - off >= 0.01
        assert (true[kept] <= 0).sum() <= 0.001 * kept.sum()
        if off > 0:  # the smallest such offset: just below it, the target is not met
            lower = pred - (off - 2e-9) >= 0.01
            assert (true[lower] <= 0).sum() > 0.001 * lower.sum()


def test_calibrated_fit_meets_its_target_on_the_calibration_set(panda_pair, fitted, data):
    Q, clr = data
    model = ClearanceModel(panda_pair, fitted.model_file)
    pred = model.clearance_batch(Q[200:])
    off = calibration_offset(pred, clr[200:], 0.01, 0.001)
    m = clearance_metrics(pred - off, clr[200:], 0.01)
    assert m["missed_at_margin"] <= 0.001


def _raw(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda a: a.pop("weights"), "missing key"),
        (lambda a: a.update(extra=np.zeros(2)), "unexpected key"),
        (lambda a: a.update(weights=a["weights"].astype(np.float32)), "'weights' has dtype"),
        (lambda a: a.update(weights=a["weights"][:, :-1]), "'weights' has shape"),
        (lambda a: a.update(centres=a["centres"][:, :, :-1]), "'centres' has shape"),
        (lambda a: a["centres"].__setitem__((0, 0, 0), np.nan), "non-finite"),
        (lambda a: a.update(pairs=a["pairs"] + 100), "'pairs' must hold"),
        (lambda a: a["input_scale"].__setitem__((0, 0), 0.0), "'input_scale' must be > 0"),
        (lambda a: a.update(cap=np.array(-0.1)), "'cap' must be > 0"),
        (lambda a: a.update(offset=np.array(-0.1)), "'offset' must be ≥ 0"),
        (lambda a: a.update(body_radius=a["body_radius"][:-1]), "'body_radius' has shape"),
        (lambda a: a.update(kind=np.array("other")), "unknown model kind"),
        (
            lambda a: a.update(format_version=np.array(2, dtype=np.int64)),
            "format version 2 is not supported for a clearance model",
        ),
        (lambda a: a.update(metadata=np.array("[1]")), "JSON object"),
    ],
)
def test_malformed_clearance_files_are_refused(tmp_path, panda_pair, fitted, edit, message):
    path = save_model(tmp_path / "c.npz", fitted.model_file)
    raw = _raw(path)
    edit(raw)
    raw["checksum"] = np.array(model_checksum(raw))
    bad = tmp_path / "bad.npz"
    with open(bad, "wb") as fh:
        np.savez(fh, **raw)
    with pytest.raises(ModelFormatError, match=message):
        load_model(bad, panda_pair)
    assert zipfile.is_zipfile(bad)


def test_corrupted_clearance_file_fails_the_checksum(tmp_path, panda_pair, fitted):
    path = save_model(tmp_path / "c.npz", fitted.model_file)
    raw = _raw(path)
    raw["weights"] = raw["weights"] + 1e-12
    with open(path, "wb") as fh:
        np.savez(fh, **raw)
    with pytest.raises(ModelFormatError, match="checksum mismatch"):
        load_model(path, panda_pair)
