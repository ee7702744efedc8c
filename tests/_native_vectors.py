"""Test vectors shared by the Python and C++ evaluators: models, inputs and expected values.

    .venv/bin/python tests/_native_vectors.py cpp/tests/vectors     # (re)write the vectors

Writes, for each model ``NAME`` (``points``: key points; ``distances``: key points and the
inter-arm distances; ``proximities``: the proximities exp(−d/λ) of those distances alone;
``v3``, ``v2``, ``v1``: files of those versions, key points), ``NAME.npz`` (the model file)
and ``NAME.vectors.npz`` with

* ``psi`` (N, n_feat) model inputs (some far from the data) with ``gamma_psi`` (N,) and
  ``grad_psi`` (N, n_feat), computed from the defining formula
  Γ = 1 + Σᵢ cᵢ exp(−γ‖(ψ − μ)/s − xᵢ‖²) + bias − offset (not from the evaluator);
* ``phi`` (N, n_scene) scene features and ``jac`` (N, n_scene·n_q) their row-major Jacobians
  at random configurations, with the numpy evaluator's ``gamma_q``, ``grad_q`` (float64),
  ``gamma_q32``, ``grad_q32`` (float32), ``used32`` (1 where float32 was used) and ``terms``
  (Σᵢ|cᵢ|kᵢ, the size of the float32 error bound).

``corrupt/`` holds damaged or foreign files, and ``corrupt/expected.tsv`` the start of the
problem each must be refused with (checked here against the Python reader).
"""

from __future__ import annotations

import json
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.gamma import GammaModel
from multiarm_sca.runtime.model_file import ModelFile, model_checksum, read_model_file, to_arrays
from multiarm_sca.scene.inputs import ModelInput

N_SV = 120
N_ROWS = 12
SEED = 20261216
MODELS = ("points", "distances", "v2", "v1", "v3", "proximities")
#: λ [m] of the proximities model
LENGTH = 0.1


def _model_file(scene, rng, name: str) -> ModelFile:
    length = LENGTH if name == "proximities" else 0.0
    psi = ModelInput.for_arms(scene, ["left", "right"], name == "distances", length)
    cols, pairs = psi.columns, psi.distance_pairs
    Q = rng.uniform(scene.lower, scene.upper, size=(400, scene.n_active))
    F = psi.batch(scene.features(Q))
    mean, scale = F.mean(axis=0), F.std(axis=0) + 0.05
    X = (F - mean) / scale
    coef = rng.normal(size=N_SV)
    coef[3] = 0.0  # a zero coefficient (dropped by the evaluators)
    return ModelFile(
        support_vectors=X[:N_SV].copy(),
        coef=coef,
        rbf_gamma=0.6 / F.shape[1] * 3,
        bias=0.3,
        offset=0.05,
        feature_mean=mean,
        feature_scale=scale,
        feature_columns=cols,
        distance_pairs=pairs,
        proximity_length=length,
        arms=("left", "right"),
        scene_fingerprint=scene.fingerprint,
        metadata={"scene": scene.name, "feature_spec": scene.feature_spec()},
    )


def _save(path: Path, arrays: dict) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def reference(mf: ModelFile, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Γ (N,) and ∂Γ/∂ψ (N, n_feat) from the defining formula, float64."""
    x = (psi - mf.feature_mean) / mf.feature_scale
    diff = x[:, None, :] - mf.support_vectors[None]
    k = mf.coef * np.exp(-mf.rbf_gamma * (diff**2).sum(axis=-1))  # (N, n_sv)
    gamma = 1.0 + k.sum(axis=1) + mf.bias - mf.offset
    grad = -2.0 * mf.rbf_gamma * np.einsum("ns,nsf->nf", k, diff) / mf.feature_scale
    return gamma, grad


def vectors(scene, mf: ModelFile, rng) -> dict[str, np.ndarray]:
    """The vectors of one model (see the module docstring)."""
    Q = rng.uniform(scene.lower, scene.upper, size=(N_ROWS, scene.n_active))
    F = scene.features(Q)
    psi = ModelInput(
        mf.feature_columns, mf.distance_pairs, scene.n_features, mf.proximity_length
    ).batch(F)
    psi[-2] = mf.feature_mean + 9.0 * mf.feature_scale  # far: float32 falls back to float64
    psi[-1] = mf.feature_mean + 30.0 * mf.feature_scale  # very far: the shifted exponent
    gamma_psi, grad_psi = reference(mf, psi)
    model = GammaModel(scene, mf, native=False)
    kin = scene.kinematics()
    out: dict[str, list] = {k: [] for k in ("phi", "jac", "gamma_q", "grad_q", "gamma_q32")}
    out.update(grad_q32=[], used32=[], terms=[])
    for q in Q:
        kin.update(q, jacobians=True)
        phi, jac = kin.features(), kin.feature_jacobian()
        g, grad = model.gamma_and_grad_from_features(phi, jac, precision="float64")
        out["gamma_q"].append(g)
        out["grad_q"].append(grad.copy())
        g32, grad32 = model.gamma_and_grad_from_features(phi, jac, precision="float32")
        out["gamma_q32"].append(g32)
        out["grad_q32"].append(grad32.copy())
        out["used32"].append(int(model._kernel(model.input.value(phi), "float32")[2]))
        x = (model.input.value(phi) - mf.feature_mean) / mf.feature_scale
        sq = ((x - mf.support_vectors) ** 2).sum(axis=1)
        out["terms"].append(float((np.abs(mf.coef) * np.exp(-mf.rbf_gamma * sq)).sum()))
        out["phi"].append(phi.copy())
        out["jac"].append(jac.reshape(-1).copy())
    arrays = {k: np.asarray(v) for k, v in out.items()}
    arrays["used32"] = arrays["used32"].astype(np.int64)
    arrays.update(psi=psi, gamma_psi=gamma_psi, grad_psi=grad_psi)
    return arrays


def _corruptions(good: dict[str, np.ndarray]) -> dict[str, tuple[dict | bytes, str]]:
    """name -> (arrays with a re-computed checksum, or raw bytes; expected problem start)."""

    def changed(**kw) -> dict:
        a = dict(good)
        for k, v in kw.items():
            if v is None:
                a.pop(k)
            else:
                a[k] = v
        a["checksum"] = np.array(model_checksum(a))
        return a

    tampered = dict(good)
    sv = good["support_vectors"].copy()
    sv[0, 0] += 1e-6
    tampered["support_vectors"] = sv  # stored checksum kept: the content changed
    cols = good["feature_columns"].copy()
    cols[1] = cols[0]
    pairs = good["distance_pairs"].copy()
    self_pair, far_pair = pairs.copy(), pairs.copy()
    self_pair[0, 1] = self_pair[0, 0]
    far_pair[0, 1] = 99
    nan_coef = good["coef"].copy()
    nan_coef[2] = np.nan
    zero_scale = good["feature_scale"].copy()
    zero_scale[4] = 0.0
    return {
        "tampered": (tampered, "checksum mismatch"),
        "no_checksum": (changed(checksum=None) | {"checksum": None}, "missing key(s) checksum"),
        "missing_coef": (changed(coef=None), "missing key(s) coef"),
        "extra_key": (changed(extra=np.zeros(3)), "unexpected key(s) extra"),
        "foreign_format": (changed(format=np.array("other-format")), "format is 'other-format'"),
        "version5": (
            changed(format_version=np.array(5, dtype=np.int64)),
            "format version 5 is not supported",
        ),
        "v3_with_proximity": (
            changed(format_version=np.array(3, dtype=np.int64)),
            "unexpected key(s) proximity_length",
        ),
        "negative_proximity": (
            changed(proximity_length=np.array(-0.1)),
            "'proximity_length': proximity length must be a finite number ≥ 0 [m]",
        ),
        "proximity_count": (
            changed(proximity_length=np.array(0.1)),
            "'distance_pairs' (36) make 36 proximity features, the support vectors have 72",
        ),
        "v3_without_kind": (changed(kind=None), "missing key(s) kind"),
        "clearance_kind": (changed(kind=np.array("clearance")), "is a clearance model"),
        "unknown_kind": (changed(kind=np.array("other")), "unknown model kind 'other'"),
        "float32_sv": (
            changed(support_vectors=good["support_vectors"].astype(np.float32)),
            "'support_vectors' has dtype float32, expected float64",
        ),
        "coef_2d": (changed(coef=good["coef"][:, None]), "'coef' has shape (6, 1), expected 1"),
        "nan_coef": (changed(coef=nan_coef), "'coef' contains non-finite values"),
        "short_coef": (changed(coef=good["coef"][:-1]), "'coef' has shape (5,), expected (6,)"),
        "zero_scale": (changed(feature_scale=zero_scale), "'feature_scale' must be > 0"),
        "negative_gamma": (changed(rbf_gamma=np.array(-0.5)), "'rbf_gamma' must be > 0"),
        "negative_offset": (changed(offset=np.array(-1.0)), "'offset' must be ≥ 0"),
        "repeated_columns": (
            changed(feature_columns=cols),
            "'feature_columns' must be distinct non-negative column indices",
        ),
        "same_arms": (changed(arms=np.array(["left", "left"])), "'arms' must name two different"),
        "bad_json": (changed(metadata=np.array('{"scene": ')), "'metadata' is not valid JSON"),
        "json_list": (changed(metadata=np.array("[1, 2]")), "'metadata' must be a JSON object"),
        "self_pair": (
            changed(distance_pairs=self_pair),
            "'distance_pairs': a distance pair joins a point to itself",
        ),
        "far_pair": (
            changed(distance_pairs=far_pair),
            "'distance_pairs': distance pairs index points outside",
        ),
        "pairs_count": (
            changed(distance_pairs=pairs[:-1]),
            "'feature_columns' (36) and 'distance_pairs' (35) make 71 features",
        ),
        "v1_with_pairs": (
            changed(format_version=np.array(1, dtype=np.int64), kind=None),
            "unexpected key(s) distance_pairs",
        ),
        "v2_with_kind": (
            changed(format_version=np.array(2, dtype=np.int64)),
            "unexpected key(s) kind",
        ),
        "foreign_npz": ({"weights": np.ones(3), "checksum": np.array("x")}, "missing key(s)"),
        "not_a_zip": (b"this is not a model file\n" * 8, "not an .npz archive"),
    }


def write_corrupt(folder: Path, good_path: Path) -> list[tuple[str, str]]:
    """Write the corrupted files of ``folder`` from a good distances model; returns
    (file name, expected problem start), each checked against the Python reader."""
    folder.mkdir(parents=True, exist_ok=True)
    with np.load(good_path) as npz:
        good = {k: npz[k] for k in npz.files}
    cases = []
    for name, (content, expect) in _corruptions(good).items():
        path = folder / f"{name}.npz"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            _save(path, {k: v for k, v in content.items() if v is not None})
        cases.append((path.name, expect))
    raw = good_path.read_bytes()
    (folder / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    cases.append(("truncated.npz", "not an .npz archive"))
    # one byte of the stored coefficients changed in place: the zip CRC no longer matches
    with zipfile.ZipFile(good_path) as z:
        info = z.getinfo("coef.npy")
    data = bytearray(raw)
    at = raw.index(b"coef.npy", info.header_offset) + 8 + len(info.extra) + 128 + 8
    assert at < info.header_offset + 30 + len(info.filename) + info.file_size
    data[at] ^= 0x01
    (folder / "bad_crc.npz").write_bytes(bytes(data))
    cases.append(("bad_crc.npz", "not a readable .npz archive"))
    for fname, expect in cases:
        try:
            read_model_file(folder / fname)
        except ModelFormatError as exc:
            if not exc.problem.startswith(expect):
                raise AssertionError(
                    f"{fname}: Python says {exc.problem!r}, not {expect!r}"
                ) from None
        else:
            raise AssertionError(f"{fname}: the Python reader accepts it")
    (folder / "expected.tsv").write_text("".join(f"{f}\t{e}\n" for f, e in cases))
    return cases


def write_all(folder: Path) -> None:
    """Write every model, its vectors and the corrupted files into ``folder``."""
    from multiarm_sca.scene import load_scene

    scene = load_scene("panda-pair")
    rng = np.random.default_rng(SEED)
    folder.mkdir(parents=True, exist_ok=True)
    for name in MODELS:
        mf = _model_file(scene, rng, name)
        arrays = to_arrays(mf)
        if name in ("v1", "v2", "v3"):  # 3: no proximity_length; 2: no kind; 1: no pairs
            version = int(name[1])
            arrays.pop("proximity_length")
            if version <= 2:
                arrays.pop("kind")
            if version == 1:
                arrays.pop("distance_pairs")
            arrays.pop("checksum")
            arrays["format_version"] = np.array(version, dtype=np.int64)
            arrays["checksum"] = np.array(model_checksum(arrays))
        _save(folder / f"{name}.npz", arrays)
        mf = read_model_file(folder / f"{name}.npz")
        assert mf.format_version == {"v1": 1, "v2": 2, "v3": 3}.get(name, 4)
        _save(folder / f"{name}.vectors.npz", vectors(scene, mf, rng))
        if name == "distances":  # the corrupted files start from a small copy of it
            small = replace(mf, support_vectors=mf.support_vectors[:6], coef=mf.coef[:6])
            base = folder / "corrupt" / "good.npz"
            base.parent.mkdir(exist_ok=True)
            _save(base, to_arrays(small))
    write_corrupt(folder / "corrupt", folder / "corrupt" / "good.npz")
    (folder / "README").write_text(
        "Written by tests/_native_vectors.py (see its docstring); read by cpp/tests and "
        "tests/test_native.py.\n" + json.dumps({"models": MODELS, "seed": SEED}) + "\n"
    )


if __name__ == "__main__":
    write_all(Path(sys.argv[1] if len(sys.argv) > 1 else "cpp/tests/vectors"))
