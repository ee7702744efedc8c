"""Checks shared by the readers of both model kinds: the keys and the per-field dtypes and
shapes of stored arrays, and a model's scene identity (fingerprint and arm names)."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from multiarm_sca.runtime.errors import ModelFormatError

if TYPE_CHECKING:
    from multiarm_sca.scene import Scene

#: a field's dtype kind ("f" float64, "i" int64, "U" str) and number of dimensions
Schema = Mapping[str, tuple[str, int]]


def check_keys(arrays: Mapping[str, np.ndarray], schema: Schema, fail: Callable) -> None:
    """Every key of ``schema`` is present and no other (a ``checksum`` may be)."""
    missing = sorted(set(schema) - set(arrays))
    if missing:
        fail(f"missing key(s) {', '.join(missing)}")
    extra = sorted(set(arrays) - set(schema) - {"checksum"})
    if extra:
        fail(f"unexpected key(s) {', '.join(extra)}")


def check_fields(arrays: Mapping[str, np.ndarray], schema: Schema, fail: Callable) -> None:
    """Every field has the dtype and number of dimensions of ``schema``; floats are finite."""
    for name, (kind, ndim) in schema.items():
        a = arrays[name]
        if a.dtype.kind != kind or (kind != "U" and a.dtype.itemsize != 8):
            want = {"f": "float64", "i": "int64", "U": "str"}[kind]
            fail(f"'{name}' has dtype {a.dtype}, expected {want}")
        if a.ndim != ndim:
            fail(f"'{name}' has shape {a.shape}, expected {ndim} dimension(s)")
        if kind == "f" and not np.all(np.isfinite(a)):
            fail(f"'{name}' contains non-finite values")


def check_arms_and_metadata(arrays: Mapping[str, np.ndarray], fail: Callable) -> None:
    """``arms`` names two different arms and ``metadata`` is a JSON object."""
    arms = arrays["arms"]
    if arms.shape != (2,) or arms[0] == arms[1]:
        fail(f"'arms' must name two different arms, got {arms.tolist()}")
    try:
        meta = json.loads(str(arrays["metadata"]))
    except json.JSONDecodeError as exc:
        fail(f"'metadata' is not valid JSON: {exc}")
    if not isinstance(meta, dict):
        fail("'metadata' must be a JSON object")


def check_scene_identity(scene: Scene, fingerprint: str, arms, path: str | Path | None) -> None:
    """The model was made for ``scene`` (same fingerprint) and names two of its arms, or
    :class:`ModelFormatError`."""
    if fingerprint != scene.fingerprint:
        raise ModelFormatError(
            path,
            f"scene fingerprint {fingerprint[:8]}… does not match scene "
            f"'{scene.name}' ({scene.fingerprint[:8]}…)",
        )
    names = [a.name for a in scene.arms]
    for arm in arms:
        if arm not in names:
            raise ModelFormatError(
                path, f"arm '{arm}' is not in scene '{scene.name}' (arms: {', '.join(names)})"
            )
