"""The clearance kind of the model file (format v3, ``kind = "clearance"``): a learned
inter-arm clearance d̂(q) of one arm pair, plain arrays, no pickle.

Model (float64; B bodies, P body pairs, M basis functions per pair, n_in = 13 inputs)::

    body b: capsule segment body_segments[b] (2, 3) and key points body_points[b] (4, 3),
            both in the frame of Pinocchio joint body_joint[b]; radius body_radius[b]
    pair k = (i, j) = pairs[k]:
        c_k   = ‖w_i − w_j‖ − r_i − r_j        capsule distance (w: closest segment points) [m]
        x_k   = [R_iᵀ (P_j − t_i) (12,) ; c_k]  key points of body j in the frame of body i
        z_k   = (x_k − input_mean[k]) / input_scale[k]
        r_k   = clip(Σ_m weights[k, m] exp(−rbf_gamma ‖z_k − centres[k, m]‖²)
                     + weights[k, M:M+n_in] · z_k + weights[k, −1],  residual_bounds[k])
        d_k   = c_k + r_k
    d̂(q) = min(min_k d_k − offset, cap)                                                 [m]

Keys: ``format`` (``"multiarm-sca-gamma"``), ``format_version`` (3), ``kind``
(``"clearance"``), ``body_joint`` int64 (B,), ``body_segments`` float64 (B, 2, 3),
``body_radius`` float64 (B,), ``body_points`` float64 (B, 4, 3), ``pairs`` int64 (P, 2),
``centres`` float64 (P, M, n_in), ``weights`` float64 (P, M + n_in + 1), ``input_mean``,
``input_scale`` float64 (P, n_in), ``residual_bounds`` float64 (P, 2), ``rbf_gamma``,
``cap``, ``offset``, ``margin`` float64 scalars, ``arms`` str (2,), ``scene_fingerprint``
str, ``metadata`` str (JSON object) and ``checksum`` (as for Γ models:
:func:`~multiarm_sca.runtime.file_format.model_checksum`).

Support geometry (files with the key ``geometry`` = ``"support"``; files without it are the
capsule geometry above and load as before). The geometric term of a pair is the support gap
g_k of the bodies' convex hulls (:mod:`multiarm_sca.runtime.support_gap`, searched from the
bodies' centre direction), a lower bound of their distance, and the residual is learned on
top of it; the calibration is a monotone piecewise-linear map of the minimum::

    hull_points[b] (V, 3)      hull vertices of body b in its joint frame (padded by repeats)
    search_cones (S, U, 3)     the direction search stages
    support_bounds[k] (2,)     range of g_k − c_k seen in training (pruning)
    x_k = [R_iᵀ (P_j − t_i) (12,) ; g_k],   d_k = g_k + r_k
    d̂(q) = min(calibrate(min_k d_k), cap),  calibrate: through calibration_knots (K, 2)
           (raw, calibrated) [m], slope 1 outside them

Extra keys: ``geometry`` str, ``hull_points`` float64 (B, V, 3), ``search_cones`` float64
(S, U, 3), ``support_bounds`` float64 (P, 2), ``calibration_knots`` float64 (K ≥ 2, 2), both
columns strictly increasing. ``offset`` then holds the raw level minus the margin at the
margin's knot (informational).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.file_checks import check_arms_and_metadata, check_fields, check_keys
from multiarm_sca.runtime.file_format import FORMAT, json_default, model_checksum, verify_checksum

KIND = "clearance"
#: the format version clearance files are written and read in
CLEARANCE_VERSION = 3
#: inputs of each pair's residual: 4 key points (12) and the capsule distance
N_INPUTS = 13

#: key -> (dtype kind, ndim)
SCHEMA: dict[str, tuple[str, int]] = {
    "format": ("U", 0),
    "format_version": ("i", 0),
    "kind": ("U", 0),
    "body_joint": ("i", 1),
    "body_segments": ("f", 3),
    "body_radius": ("f", 1),
    "body_points": ("f", 3),
    "pairs": ("i", 2),
    "centres": ("f", 3),
    "weights": ("f", 2),
    "input_mean": ("f", 2),
    "input_scale": ("f", 2),
    "residual_bounds": ("f", 2),
    "rbf_gamma": ("f", 0),
    "cap": ("f", 0),
    "offset": ("f", 0),
    "margin": ("f", 0),
    "arms": ("U", 1),
    "scene_fingerprint": ("U", 0),
    "metadata": ("U", 0),
}

#: the keys of the support geometry (all present or none)
SUPPORT_SCHEMA: dict[str, tuple[str, int]] = {
    "geometry": ("U", 0),
    "hull_points": ("f", 3),
    "search_cones": ("f", 3),
    "support_bounds": ("f", 2),
    "calibration_knots": ("f", 2),
}
GEOMETRIES = ("support",)
#: the arrays of the support geometry (the fields of :class:`ClearanceModelFile` of that name)
SUPPORT_ARRAYS = tuple(k for k in SUPPORT_SCHEMA if k != "geometry")


@dataclass
class ClearanceModelFile:
    """The content of a clearance model file (see the module docstring for each field)."""

    body_joint: np.ndarray
    body_segments: np.ndarray
    body_radius: np.ndarray
    body_points: np.ndarray
    pairs: np.ndarray
    centres: np.ndarray
    weights: np.ndarray
    input_mean: np.ndarray
    input_scale: np.ndarray
    residual_bounds: np.ndarray
    rbf_gamma: float
    cap: float
    offset: float
    margin: float
    arms: tuple[str, str]
    scene_fingerprint: str
    metadata: dict[str, Any] = field(default_factory=dict)
    format_version: int = CLEARANCE_VERSION
    hull_points: np.ndarray | None = None
    search_cones: np.ndarray | None = None
    support_bounds: np.ndarray | None = None
    calibration_knots: np.ndarray | None = None

    @property
    def geometry(self) -> str:
        """``"support"`` (hull support gaps) or ``"capsule"`` (files without hull points)."""
        return "capsule" if self.hull_points is None else "support"

    @property
    def n_pairs(self) -> int:
        return int(np.shape(self.pairs)[0])

    @property
    def n_basis(self) -> int:
        """Basis functions per pair (M)."""
        return int(np.shape(self.centres)[1])

    @property
    def n_parameters(self) -> int:
        """Stored numbers of the learned part (centres and weights)."""
        return int(np.size(self.centres) + np.size(self.weights))


def to_arrays(model: ClearanceModelFile, path: str | Path | None = None) -> dict[str, np.ndarray]:
    """The stored arrays of ``model`` (validated, with checksum)."""
    try:
        metadata = json.dumps(dict(model.metadata), sort_keys=True, default=json_default)
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(path, f"metadata is not JSON serialisable: {exc}") from None
    f64 = np.float64
    try:
        arrays: dict[str, np.ndarray] = {
            "format": np.array(FORMAT),
            "format_version": np.array(CLEARANCE_VERSION, dtype=np.int64),
            "kind": np.array(KIND),
            "body_joint": np.asarray(model.body_joint, dtype=np.int64),
            "body_segments": np.asarray(model.body_segments, dtype=f64),
            "body_radius": np.asarray(model.body_radius, dtype=f64),
            "body_points": np.asarray(model.body_points, dtype=f64),
            "pairs": np.asarray(model.pairs, dtype=np.int64).reshape(-1, 2),
            "centres": np.asarray(model.centres, dtype=f64),
            "weights": np.asarray(model.weights, dtype=f64),
            "input_mean": np.asarray(model.input_mean, dtype=f64),
            "input_scale": np.asarray(model.input_scale, dtype=f64),
            "residual_bounds": np.asarray(model.residual_bounds, dtype=f64),
            "rbf_gamma": np.array(model.rbf_gamma, dtype=f64),
            "cap": np.array(model.cap, dtype=f64),
            "offset": np.array(model.offset, dtype=f64),
            "margin": np.array(model.margin, dtype=f64),
            "arms": np.asarray([str(a) for a in model.arms]),
            "scene_fingerprint": np.array(str(model.scene_fingerprint)),
            "metadata": np.array(metadata),
        }
        if model.geometry == "support":
            arrays["geometry"] = np.array("support")
            arrays.update({k: np.asarray(getattr(model, k), dtype=f64) for k in SUPPORT_ARRAYS})
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(path, f"cannot convert a field to its array type: {exc}") from None
    validate_arrays(arrays, path)
    arrays["checksum"] = np.array(model_checksum(arrays))
    return arrays


def validate_arrays(arrays: Mapping[str, np.ndarray], path: str | Path | None = None) -> None:
    """Check keys, dtypes, shapes and values of a clearance model (a ``checksum`` may be
    present; see ``file_format.verify_checksum``); raise :class:`ModelFormatError` naming the
    first problem."""

    def fail(problem: str) -> None:
        raise ModelFormatError(path, problem)

    support = any(k in arrays for k in SUPPORT_SCHEMA)
    schema = {**SCHEMA, **SUPPORT_SCHEMA} if support else SCHEMA
    check_keys(arrays, schema, fail)
    check_fields(arrays, schema, fail)
    if str(arrays["format"]) != FORMAT:
        fail(f"format is '{arrays['format']}', expected '{FORMAT}'")
    if int(arrays["format_version"]) != CLEARANCE_VERSION:
        fail(
            f"format version {int(arrays['format_version'])} is not supported for a clearance "
            f"model (this package reads version {CLEARANCE_VERSION})"
        )
    if str(arrays["kind"]) != KIND:
        fail(f"kind is '{arrays['kind']}', expected '{KIND}'")
    n_b = arrays["body_joint"].shape[0]
    if n_b == 0:
        fail("'body_joint' is empty: a clearance model needs bodies")
    body_shapes: tuple[tuple[str, tuple[int, ...]], ...] = (
        ("body_segments", (n_b, 2, 3)),
        ("body_radius", (n_b,)),
        ("body_points", (n_b, 4, 3)),
    )
    for name, shape in body_shapes:
        if arrays[name].shape != shape:
            fail(f"'{name}' has shape {arrays[name].shape}, expected {shape}")
    if np.any(arrays["body_joint"] < 0):
        fail("'body_joint' must hold joint indices ≥ 0")
    if np.any(arrays["body_radius"] < 0):
        fail("'body_radius' must be ≥ 0")
    pairs = arrays["pairs"]
    n_p = pairs.shape[0]
    if n_p == 0 or pairs.shape[1] != 2:
        fail(f"'pairs' has shape {pairs.shape}, expected (P ≥ 1, 2)")
    if np.any(pairs < 0) or np.any(pairs >= n_b) or np.any(pairs[:, 0] == pairs[:, 1]):
        fail(f"'pairs' must hold two different body indices in [0, {n_b})")
    cen = arrays["centres"]
    if cen.shape[0] != n_p or cen.shape[2] != N_INPUTS:
        fail(f"'centres' has shape {cen.shape}, expected ({n_p}, M, {N_INPUTS})")
    m = cen.shape[1]
    shapes: tuple[tuple[str, tuple[int, ...]], ...] = (
        ("weights", (n_p, m + N_INPUTS + 1)),
        ("input_mean", (n_p, N_INPUTS)),
        ("input_scale", (n_p, N_INPUTS)),
        ("residual_bounds", (n_p, 2)),
    )
    for name, shape in shapes:
        if arrays[name].shape != shape:
            fail(f"'{name}' has shape {arrays[name].shape}, expected {shape}")
    if np.any(arrays["input_scale"] <= 0):
        fail("'input_scale' must be > 0")
    rb = arrays["residual_bounds"]
    if np.any(rb[:, 0] > rb[:, 1]):
        fail("'residual_bounds' must have lower ≤ upper")
    if float(arrays["rbf_gamma"]) <= 0:
        fail(f"'rbf_gamma' must be > 0, got {float(arrays['rbf_gamma'])}")
    if float(arrays["cap"]) <= 0:
        fail(f"'cap' must be > 0 [m], got {float(arrays['cap'])}")
    if float(arrays["offset"]) < 0:
        fail(f"'offset' must be ≥ 0 [m], got {float(arrays['offset'])}")
    if float(arrays["margin"]) < 0:
        fail(f"'margin' must be ≥ 0 [m], got {float(arrays['margin'])}")
    check_arms_and_metadata(arrays, fail)
    if support:
        _validate_support(arrays, n_b, n_p, fail)


def _validate_support(arrays: Mapping[str, np.ndarray], n_b: int, n_p: int, fail) -> None:
    if str(arrays["geometry"]) not in GEOMETRIES:
        fail(f"unknown geometry '{arrays['geometry']}' (geometries: {', '.join(GEOMETRIES)})")
    hp = arrays["hull_points"]
    if hp.shape[0] != n_b or hp.shape[1] < 1 or hp.shape[2] != 3:
        fail(f"'hull_points' has shape {hp.shape}, expected ({n_b}, V ≥ 1, 3)")
    sc = arrays["search_cones"]
    if sc.shape[0] < 1 or sc.shape[1] < 1 or sc.shape[2] != 3:
        fail(f"'search_cones' has shape {sc.shape}, expected (S ≥ 1, U ≥ 1, 3)")
    if np.any(np.abs(np.linalg.norm(sc, axis=2) - 1.0) > 1e-9):
        fail("'search_cones' must hold unit vectors")
    if arrays["support_bounds"].shape != (n_p, 2):
        fail(f"'support_bounds' has shape {arrays['support_bounds'].shape}, expected ({n_p}, 2)")
    if np.any(arrays["support_bounds"][:, 0] > arrays["support_bounds"][:, 1]):
        fail("'support_bounds' must have lower ≤ upper")
    kn = arrays["calibration_knots"]
    if kn.shape[0] < 2 or kn.shape[1] != 2:
        fail(f"'calibration_knots' has shape {kn.shape}, expected (K ≥ 2, 2)")
    if np.any(np.diff(kn[:, 0]) <= 0) or np.any(np.diff(kn[:, 1]) <= 0):
        fail("'calibration_knots' must be strictly increasing in both columns")


def from_arrays(
    arrays: Mapping[str, np.ndarray], path: str | Path | None = None
) -> ClearanceModelFile:
    """Validate stored arrays (fields and checksum) and build the :class:`ClearanceModelFile`."""
    validate_arrays(arrays, path)
    verify_checksum(arrays, path)
    arms = arrays["arms"]
    return ClearanceModelFile(
        body_joint=np.array(arrays["body_joint"]),
        body_segments=np.array(arrays["body_segments"]),
        body_radius=np.array(arrays["body_radius"]),
        body_points=np.array(arrays["body_points"]),
        pairs=np.array(arrays["pairs"]),
        centres=np.array(arrays["centres"]),
        weights=np.array(arrays["weights"]),
        input_mean=np.array(arrays["input_mean"]),
        input_scale=np.array(arrays["input_scale"]),
        residual_bounds=np.array(arrays["residual_bounds"]),
        rbf_gamma=float(arrays["rbf_gamma"]),
        cap=float(arrays["cap"]),
        offset=float(arrays["offset"]),
        margin=float(arrays["margin"]),
        arms=(str(arms[0]), str(arms[1])),
        scene_fingerprint=str(arrays["scene_fingerprint"]),
        metadata=json.loads(str(arrays["metadata"])),
        format_version=int(arrays["format_version"]),
        **({k: np.array(arrays[k]) for k in SUPPORT_ARRAYS} if "geometry" in arrays else {}),
    )
