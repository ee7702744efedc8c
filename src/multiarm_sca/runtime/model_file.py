"""The model file, format v4: one ``.npz`` per arm-pair model, plain arrays, no pickle.

Version 4 adds ``proximity_length`` (float64 scalar λ [m], ≥ 0) to Γ models: with λ > 0 the
model input is the proximities ``exp(−d/λ)`` of the distance pairs alone (see below); with 0
it is what it was in version 3. Version 3 adds the key ``kind``: ``"gamma"`` (the boundary Γ
below, version 2 plus ``kind``) or ``"clearance"`` (a learned clearance d̂, its keys in
:mod:`multiarm_sca.runtime.clearance_file`). Versions 1 and 2 hold Γ models (no ``kind``).

Decision function (float64)::

    φ_c  = φ(q)[feature_columns]                         key points of the two arms (3m,)
    ψ    = [φ_c ; ‖p_i − p_j‖ for (i, j) in distance_pairs]   (n_feat = 3m + k,)
           or, with proximity_length λ > 0,
    ψ    = [exp(−‖p_i − p_j‖ / λ) for (i, j) in distance_pairs]  (n_feat = k ≥ 1,)
    x    = (ψ − feature_mean) / feature_scale
    h(x) = Σᵢ coef[i] · exp(−rbf_gamma · ‖x − support_vectors[i]‖²) + bias
    Γ(q) = 1 + h(x) − offset

(p_i: point i of φ_c; see :mod:`multiarm_sca.scene.distances`). ``Γ < 1`` collided, ``Γ = 1``
boundary, ``Γ > 1`` free. Keys (exact names, see ``MODEL_FORMAT``): ``format``
(``"multiarm-sca-gamma"``), ``format_version`` (int64, 4), ``kind`` (str, ``"gamma"``),
``support_vectors`` (float64 (n_sv, n_feat)), ``coef`` (float64 (n_sv,)), ``rbf_gamma``,
``bias``, ``offset`` (float64 scalars), ``feature_mean``, ``feature_scale`` (float64 (n_feat,)),
``feature_columns`` (int64 (3m,)), ``distance_pairs`` (int64 (k, 2), k may be 0),
``proximity_length`` (float64 scalar, version 4),
``arms`` (str (2,)), ``scene_fingerprint`` (str), ``metadata`` (str, JSON object) and
``checksum``: the hex SHA-256 over every other key, sorted by name, of
``name.encode() + array.tobytes() + str(dtype).encode() + str(shape).encode()``.
Version 1 files (no ``distance_pairs``: x from the key points alone), version 2 files (no
``kind``) and version 3 files (no ``proximity_length``: 0) are read as well; Γ files are
always written as version 4 (clearance files as version 3).

The writer (:func:`save_model`) validates before writing and writes atomically; the reader
(:func:`read_model_file`) refuses archives whose members are implausibly large before it
inflates them (:mod:`.archive`), then validates keys, dtypes, shapes, finiteness,
``feature_scale > 0`` and the checksum. Scene checks (fingerprint, arms, feature columns) are
done by :func:`multiarm_sca.runtime.load_model`.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.files import write_npz
from multiarm_sca.runtime import clearance_file
from multiarm_sca.runtime.archive import read_npz_arrays
from multiarm_sca.runtime.clearance_file import ClearanceModelFile
from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.file_checks import check_arms_and_metadata, check_fields, check_keys
from multiarm_sca.runtime.file_format import FORMAT, model_checksum, verify_checksum
from multiarm_sca.runtime.file_format import json_default as _json_default
from multiarm_sca.runtime.model_names import resolve_model_path
from multiarm_sca.scene.distances import check_pairs, check_proximity_length, no_pairs
from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.scene import Scene

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "KEYS",
    "KINDS",
    "READ_VERSIONS",
    "ModelFile",
    "file_kind",
    "model_checksum",
    "parse_arrays",
    "read_any_model_file",
    "read_arrays",
    "read_model_file",
    "save_model",
    "scene_of_model",
    "to_arrays",
    "validate_arrays",
    "verify_checksum",
]

FORMAT_VERSION = 4
#: versions this package reads
READ_VERSIONS = (1, 2, 3, 4)
#: the model kinds of version 3
KINDS = ("gamma", "clearance")

#: key -> (dtype kind, ndim) of the stored arrays ("U": unicode string)
_SCHEMA: dict[str, tuple[str, int]] = {
    "format": ("U", 0),
    "format_version": ("i", 0),
    "support_vectors": ("f", 2),
    "coef": ("f", 1),
    "rbf_gamma": ("f", 0),
    "bias": ("f", 0),
    "offset": ("f", 0),
    "feature_mean": ("f", 1),
    "feature_scale": ("f", 1),
    "feature_columns": ("i", 1),
    "distance_pairs": ("i", 2),
    "proximity_length": ("f", 0),
    "kind": ("U", 0),
    "arms": ("U", 1),
    "scene_fingerprint": ("U", 0),
    "metadata": ("U", 0),
}
KEYS = (*_SCHEMA, "checksum")
#: keys a version-1 file does not have
_NEW_IN_V2 = ("distance_pairs",)
#: keys a version-1 or version-2 file does not have
_NEW_IN_V3 = ("kind",)
#: keys a file before version 4 does not have
_NEW_IN_V4 = ("proximity_length",)


@dataclass
class ModelFile:
    """The content of a Γ model file (see the module docstring for the meaning of each field).

    Attributes:
        support_vectors: (n_sv, n_feat) basis vectors in scaled feature space.
        coef: (n_sv,) signed coefficients.
        rbf_gamma: RBF kernel parameter (scaled space), > 0.
        bias: bias of h.
        offset: calibration offset ≥ 0 subtracted from Γ (0 if uncalibrated).
        feature_mean, feature_scale: (n_feat,) standardisation of ψ, scale > 0.
        feature_columns: (3m,) columns of ``scene.features()`` the model reads (m key points).
        distance_pairs: (k, 2) pairs of those points whose distances follow them in ψ
            (n_feat = 3m + k; empty: the key points alone).
        proximity_length: λ [m] > 0: ψ is the proximities ``exp(−d/λ)`` of the pairs alone
            (n_feat = k); 0: as above.
        arms: names of the two arms the model covers.
        scene_fingerprint: ``scene.fingerprint`` at training time.
        metadata: JSON-serialisable dict (scene name, feature_spec, training settings,
            metrics, package version, created).
        format_version: format version of the file it was read from (written: 4).
    """

    support_vectors: np.ndarray
    coef: np.ndarray
    rbf_gamma: float
    bias: float
    offset: float
    feature_mean: np.ndarray
    feature_scale: np.ndarray
    feature_columns: np.ndarray
    arms: tuple[str, str]
    scene_fingerprint: str
    metadata: dict[str, Any] = field(default_factory=dict)
    distance_pairs: np.ndarray = field(default_factory=no_pairs)
    proximity_length: float = 0.0
    format_version: int = FORMAT_VERSION

    @property
    def n_support(self) -> int:
        return int(np.shape(self.support_vectors)[0])

    @property
    def n_features(self) -> int:
        return int(np.shape(self.support_vectors)[1])


def to_arrays(model: ModelFile, path: str | Path | None = None) -> dict[str, np.ndarray]:
    """The stored arrays of ``model`` (validated, with checksum)."""
    try:
        metadata = json.dumps(dict(model.metadata), sort_keys=True, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(path, f"metadata is not JSON serialisable: {exc}") from None
    try:
        arrays: dict[str, np.ndarray] = {
            "format": np.array(FORMAT),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "kind": np.array("gamma"),
            "support_vectors": np.asarray(model.support_vectors, dtype=np.float64),
            "coef": np.asarray(model.coef, dtype=np.float64),
            "rbf_gamma": np.array(model.rbf_gamma, dtype=np.float64),
            "bias": np.array(model.bias, dtype=np.float64),
            "offset": np.array(model.offset, dtype=np.float64),
            "feature_mean": np.asarray(model.feature_mean, dtype=np.float64),
            "feature_scale": np.asarray(model.feature_scale, dtype=np.float64),
            "feature_columns": np.asarray(model.feature_columns, dtype=np.int64),
            "distance_pairs": np.asarray(model.distance_pairs, dtype=np.int64).reshape(-1, 2),
            "proximity_length": np.array(model.proximity_length, dtype=np.float64),
            "arms": np.asarray([str(a) for a in model.arms]),
            "scene_fingerprint": np.array(str(model.scene_fingerprint)),
            "metadata": np.array(metadata),
        }
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(path, f"cannot convert a field to its array type: {exc}") from None
    validate_arrays(arrays, path)
    arrays["checksum"] = np.array(model_checksum(arrays))
    return arrays


def validate_arrays(arrays: Mapping[str, np.ndarray], path: str | Path | None = None) -> None:
    """Check keys, dtypes, shapes and values (a ``checksum`` may be present; see
    :func:`verify_checksum`); raise :class:`ModelFormatError` naming the first problem."""

    def fail(problem: str) -> None:
        raise ModelFormatError(path, problem)

    a_version = arrays.get("format_version")
    version = FORMAT_VERSION
    if a_version is not None and a_version.dtype.kind in "iu" and a_version.ndim == 0:
        version = int(a_version)
    schema = {
        k: v
        for k, v in _SCHEMA.items()
        if (version >= 2 or k not in _NEW_IN_V2)
        and (version >= 3 or k not in _NEW_IN_V3)
        and (version >= 4 or k not in _NEW_IN_V4)
    }
    check_keys(arrays, schema, fail)
    if arrays["format"].dtype.kind == "U" and arrays["format"].ndim == 0:
        if str(arrays["format"]) != FORMAT:
            fail(f"format is '{arrays['format']}', expected '{FORMAT}'")
    if version not in READ_VERSIONS:
        fail(
            f"format version {version} is not supported "
            f"(this package reads versions {', '.join(map(str, READ_VERSIONS))})"
        )
    if "kind" in schema and str(arrays["kind"]) != "gamma":
        fail(f"kind is '{arrays['kind']}', expected 'gamma'")
    check_fields(arrays, schema, fail)
    sv = arrays["support_vectors"]
    n_sv, n_feat = sv.shape
    if n_sv == 0 or n_feat == 0:
        fail(f"'support_vectors' has shape {sv.shape}: it needs at least one vector and feature")
    if arrays["coef"].shape != (n_sv,):
        fail(f"'coef' has shape {arrays['coef'].shape}, expected ({n_sv},) like support_vectors")
    for name in ("feature_mean", "feature_scale"):
        if arrays[name].shape != (n_feat,):
            fail(f"'{name}' has shape {arrays[name].shape}, expected ({n_feat},)")
    pairs = arrays["distance_pairs"] if "distance_pairs" in arrays else no_pairs()
    n_cols = arrays["feature_columns"].shape[0]
    length = float(arrays["proximity_length"]) if "proximity_length" in arrays else 0.0
    problem = check_proximity_length(length)
    if problem:
        fail(f"'proximity_length': {problem}")
    if length > 0.0:
        if not len(pairs):
            fail("a proximity input (proximity_length > 0) needs distance pairs")
        if len(pairs) != n_feat:
            fail(
                f"'distance_pairs' ({len(pairs)}) make {len(pairs)} proximity features, "
                f"the support vectors have {n_feat}"
            )
    elif n_cols + len(pairs) != n_feat:
        fail(
            f"'feature_columns' ({n_cols}) and 'distance_pairs' ({len(pairs)}) make "
            f"{n_cols + len(pairs)} features, the support vectors have {n_feat}"
        )
    if len(pairs):
        if n_cols % 3:
            fail(f"'feature_columns' has {n_cols} entries: distances need whole points (3 each)")
        problem = check_pairs(pairs, n_cols // 3)
        if problem:
            fail(f"'distance_pairs': {problem}")
    if np.any(arrays["feature_scale"] <= 0):
        fail("'feature_scale' must be > 0")
    if float(arrays["rbf_gamma"]) <= 0:
        fail(f"'rbf_gamma' must be > 0, got {float(arrays['rbf_gamma'])}")
    if float(arrays["offset"]) < 0:
        fail(f"'offset' must be ≥ 0, got {float(arrays['offset'])}")
    cols = arrays["feature_columns"]
    if np.any(cols < 0) or len(np.unique(cols)) != len(cols):
        fail("'feature_columns' must be distinct non-negative column indices")
    check_arms_and_metadata(arrays, fail)


def parse_arrays(arrays: Mapping[str, np.ndarray], path: str | Path | None = None) -> ModelFile:
    """Validate stored arrays (fields and checksum) and build the :class:`ModelFile`."""
    validate_arrays(arrays, path)
    verify_checksum(arrays, path)
    arms = arrays["arms"]
    return ModelFile(
        support_vectors=np.array(arrays["support_vectors"]),
        coef=np.array(arrays["coef"]),
        rbf_gamma=float(arrays["rbf_gamma"]),
        bias=float(arrays["bias"]),
        offset=float(arrays["offset"]),
        feature_mean=np.array(arrays["feature_mean"]),
        feature_scale=np.array(arrays["feature_scale"]),
        feature_columns=np.array(arrays["feature_columns"]),
        arms=(str(arms[0]), str(arms[1])),
        scene_fingerprint=str(arrays["scene_fingerprint"]),
        metadata=json.loads(str(arrays["metadata"])),
        distance_pairs=np.array(arrays["distance_pairs"])
        if "distance_pairs" in arrays
        else no_pairs(),
        proximity_length=float(arrays["proximity_length"]) if "proximity_length" in arrays else 0.0,
        format_version=int(arrays["format_version"]),
    )


def save_model(path: str | Path, model: ModelFile | ClearanceModelFile) -> Path:
    """Validate ``model`` (a Γ or a clearance model) and write it to ``path`` (format v4,
    written atomically: a temporary file in the same folder, then renamed). Returns the
    path."""
    from multiarm_sca.runtime import clearance_file

    path = Path(path)
    if isinstance(model, clearance_file.ClearanceModelFile):
        arrays = clearance_file.to_arrays(model, path)
    else:
        arrays = to_arrays(model, path)
    return write_npz(path, arrays)


def read_arrays(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` model file, read without pickle (no validation). ``path``
    may be the name of a shipped model (:func:`~.model_names.resolve_model_path`)."""
    path = resolve_model_path(path)
    if not zipfile.is_zipfile(path):
        raise ModelFormatError(path, "not an .npz archive")
    return read_npz_arrays(path)  # member sizes checked before anything is inflated


def file_kind(arrays: Mapping[str, np.ndarray], path: str | Path | None = None) -> str:
    """The model kind of stored arrays: ``"gamma"`` for versions 1–2 (no ``kind`` key), else
    the ``kind`` key, which must be one of :data:`KINDS`."""
    kind = arrays.get("kind")
    if kind is None:
        return "gamma"
    if kind.dtype.kind != "U" or kind.ndim != 0:
        raise ModelFormatError(path, f"'kind' has dtype {kind.dtype}, expected a str scalar")
    if str(kind) not in KINDS:
        raise ModelFormatError(path, f"unknown model kind '{kind}' (kinds: {', '.join(KINDS)})")
    return str(kind)


def read_model_file(path: str | Path) -> ModelFile:
    """Read and validate a Γ model file (keys, dtypes, shapes, finiteness, scale > 0,
    checksum). A clearance model is refused (read it with :func:`read_any_model_file`).

    Raises:
        ModelFormatError: naming the file and the problem.
    """
    path = resolve_model_path(path)
    arrays = read_arrays(path)
    if file_kind(arrays, path) != "gamma":
        raise ModelFormatError(path, "is a clearance model, not a Γ model (use load_model)")
    return parse_arrays(arrays, Path(path))


def read_any_model_file(path: str | Path) -> ModelFile | ClearanceModelFile:
    """Read and validate a model file of either kind: a :class:`ModelFile` for Γ models, a
    :class:`~multiarm_sca.runtime.clearance_file.ClearanceModelFile` for clearance models.

    Raises:
        ModelFormatError: naming the file and the problem.
    """
    path = resolve_model_path(path)
    arrays = read_arrays(path)
    if file_kind(arrays, path) == "clearance":
        return clearance_file.from_arrays(arrays, Path(path))
    return parse_arrays(arrays, Path(path))


def scene_of_model(model: ModelFile, path: str | Path) -> Scene:
    """The scene a model file was trained for, from its metadata: a built-in by name, else its
    scene file or recorded spec (:func:`multiarm_sca.scene.record.scene_from_record`).

    Raises:
        ModelFormatError: the scene cannot be found or changed since (fingerprint differs).
    """
    from multiarm_sca.scene.record import scene_from_record

    meta = model.metadata
    try:
        return scene_from_record(
            meta.get("scene", "panda-pair"),
            meta.get("scene_record"),
            model.scene_fingerprint,
            f"model {path}",
        )
    except SceneError as exc:
        raise ModelFormatError(path, str(exc)) from None
