"""The dataset store: one zarr (v3) group per dataset, written chunk by chunk.

Layout of ``<out>/``::

    q         float32 (N, n_active)    joint vectors in scene order [rad or m]
    label     int8    (N,)             +1 free, −1 collided
    features  float32 (N, n_features)  φ(q) (optional)
    clearance float32 (N,)             exact signed clearance [m], clipped at the cap
                                       ``clearance_cap`` (optional; see sampling.clearance)

All arrays share the row chunking ``chunk_size``: dataset chunk k is rows
``[k·chunk_size, min((k+1)·chunk_size, N))`` and one zarr chunk of each array. Group
attributes hold the scene (name, fingerprint), the sampler and its settings, the seed, the
package versions and the progress: ``completed_chunks`` lists the chunks whose data are fully
written (updated after the data), ``complete`` is set once all are. zarr writes every file
through a temporary file and a rename, so a killed writer leaves each file either old or new.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.sampling.errors import DatasetError

FORMAT = "multiarm-sca-dataset"
FORMAT_VERSION = 1

#: attributes that must agree to resume a dataset, with how to name them in an error
IDENTITY_KEYS = {
    "scene_fingerprint": "scene",
    "sampler": "sampler",
    "sampler_settings": "sampler settings",
    "seed": "seed",
    "n": "size n",
    "chunk_size": "chunk size",
    "features": "--features",
    "arm_pair": "arm pair",
    "clearance": "--clearance",
    "clearance_cap": "clearance cap",
}


def package_versions() -> dict[str, str]:
    """Versions of the packages that determine the data."""
    out = {}
    for dist in ("multiarm-sca", "numpy", "pin", "coal", "zarr", "example-robot-data"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def chunk_rows(n: int, chunk_size: int, k: int) -> slice:
    """Rows of dataset chunk k."""
    return slice(k * chunk_size, min((k + 1) * chunk_size, n))


def n_chunks(n: int, chunk_size: int) -> int:
    return -(-n // chunk_size)


def _open_group(path: Path, mode: str):
    import zarr

    if not path.exists():
        raise DatasetError(path, "does not exist")
    if not path.is_dir():
        raise DatasetError(path, "is not a directory")
    try:
        return zarr.open_group(str(path), mode=mode)  # type: ignore[arg-type]
    except Exception as exc:  # zarr raises several types for unreadable stores
        raise DatasetError(path, f"not a zarr dataset directory ({exc})") from None


def _array_specs(attrs: dict[str, Any]) -> dict[str, tuple[tuple[int, ...], str]]:
    """Shape and dtype of each array of a dataset with these attributes."""
    n = attrs["n"]
    specs: dict[str, tuple[tuple[int, ...], str]] = {
        "q": ((n, attrs["n_active"]), "float32"),
        "label": ((n,), "int8"),
    }
    if attrs["features"]:
        specs["features"] = ((n, attrs["n_features"]), "float32")
    if attrs.get("clearance"):
        specs["clearance"] = ((n,), "float32")
    return specs


def _check_layout(path: Path, group) -> dict[str, Any]:
    attrs = dict(group.attrs)
    if attrs.get("format") != FORMAT:
        raise DatasetError(path, "not a multiarm-sca dataset (no 'format' attribute)")
    if attrs.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            path,
            f"format version {attrs.get('format_version')} is not supported "
            f"(this version reads {FORMAT_VERSION})",
        )
    arrays = set(group.array_keys())
    for name, (shape, dtype) in _array_specs(attrs).items():
        if name not in arrays:
            raise DatasetError(path, f"corrupted: array '{name}' is missing")
        arr = group[name]
        if tuple(arr.shape) != shape or str(arr.dtype) != dtype:
            raise DatasetError(
                path,
                f"corrupted: array '{name}' is {arr.dtype} {tuple(arr.shape)}, "
                f"expected {dtype} {shape}",
            )
    return attrs


@dataclass
class Dataset:
    """A dataset opened for reading (see :func:`open_dataset`).

    Attributes:
        path: the dataset directory.
        attrs: all group attributes (scene, sampler, seed, versions, progress...).
    """

    path: Path
    attrs: dict[str, Any]
    _group: Any

    @property
    def n(self) -> int:
        """Number of rows."""
        return int(self.attrs["n"])

    @property
    def scene_fingerprint(self) -> str:
        return str(self.attrs["scene_fingerprint"])

    @property
    def complete(self) -> bool:
        return bool(self.attrs.get("complete"))

    @cached_property
    def q(self) -> np.ndarray:
        """(N, n_active) float32 joint vectors, scene order [rad or m] (read on first use)."""
        return self._group["q"][:]

    @cached_property
    def label(self) -> np.ndarray:
        """(N,) int8 labels, +1 free / −1 collided."""
        return self._group["label"][:]

    @property
    def has_clearance(self) -> bool:
        """Whether the dataset stores the exact clearance."""
        return bool(self.attrs.get("clearance"))

    @cached_property
    def clearance(self) -> np.ndarray | None:
        """(N,) float32 exact signed clearance [m] clipped at ``attrs['clearance_cap']``, or
        None if the dataset has none."""
        return self._group["clearance"][:] if self.has_clearance else None

    @cached_property
    def features(self) -> np.ndarray | None:
        """(N, n_features) float32 φ(q), or None if the dataset has no features."""
        return self._group["features"][:] if self.attrs["features"] else None

    def iter_chunks(
        self, rows: int | None = None
    ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
        """Yield ``(q, label, features or None)`` numpy blocks of ``rows`` rows (default the
        store's chunk size; the last block may be shorter), in row order."""
        rows = int(rows or self.attrs["chunk_size"])
        if rows <= 0:
            raise DatasetError(self.path, f"iter_chunks needs rows > 0, got {rows}")
        g = self._group
        feats = g["features"] if self.attrs["features"] else None
        for start in range(0, self.n, rows):
            sl = slice(start, min(start + rows, self.n))
            yield g["q"][sl], g["label"][sl], None if feats is None else feats[sl]

    def check_scene(self, scene) -> None:
        """Raise :class:`DatasetError` unless the dataset was made for ``scene``."""
        if scene.fingerprint != self.scene_fingerprint:
            raise DatasetError(
                self.path,
                f"made for scene '{self.attrs['scene']}' ({self.scene_fingerprint[:12]}), "
                f"not for '{scene.name}' ({scene.fingerprint[:12]})",
            )

    def summary(self) -> str:
        """Human-readable description: size, label balance, scene, sampler, seed, progress."""
        a = self.attrs
        done = len(a.get("completed_chunks", []))
        lines = [
            f"dataset     {self.path}",
            f"status      {'complete' if self.complete else 'INCOMPLETE'} "
            f"({done}/{a['n_chunks']} chunks of {a['chunk_size']} rows)",
            f"rows        {self.n}   q {a['n_active']} joints"
            + (f"   features {a['n_features']}" if a["features"] else "   no features")
            + (f"   clearance (cap {a['clearance_cap']} m)" if a.get("clearance") else ""),
            f"scene       {a['scene']}  fingerprint {a['scene_fingerprint']}",
            f"sampler     {a['sampler']} {a['sampler_settings']}   seed {a['seed']}"
            + (f"   arm pair {a['arm_pair']}" if a.get("arm_pair") else ""),
        ]
        if self.complete:
            n_col = int((self.label == -1).sum())
            lines.append(
                f"labels      collided {n_col} ({n_col / max(self.n, 1):.4f})   "
                f"free {self.n - n_col} ({(self.n - n_col) / max(self.n, 1):.4f})"
            )
        if a.get("base_collision_rate") is not None:
            lines.append(
                f"base rate   {a['base_collision_rate']:.5f} collided among "
                f"{a['n_seen']} uniform draws"
            )
        if a.get("generation_seconds") is not None:
            lines.append(f"generation  {a['generation_seconds']:.1f} s wall time")
        lines.append(
            "versions    " + ", ".join(f"{k} {v}" for k, v in a.get("versions", {}).items())
        )
        return "\n".join(lines)


def open_dataset(path: str | Path, allow_incomplete: bool = False) -> Dataset:
    """Open a dataset directory for reading.

    Raises:
        DatasetError: the directory does not exist, is not a multiarm-sca dataset, has
            missing or mis-shaped arrays, or (unless ``allow_incomplete``) is not complete.
    """
    path = Path(path)
    group = _open_group(path, "r")
    try:
        attrs = _check_layout(path, group)
    except KeyError as exc:
        raise DatasetError(path, f"corrupted: attribute {exc} is missing") from None
    if not allow_incomplete and not attrs.get("complete"):
        raise DatasetError(
            path,
            f"incomplete ({len(attrs.get('completed_chunks', []))} of {attrs['n_chunks']} "
            "chunks); finish it with `multiarm-sca dataset generate ... --resume`",
        )
    return Dataset(path, attrs, group)


class DatasetWriter:
    """Creates or resumes a dataset and records finished chunks (single writer)."""

    def __init__(self, path: Path, group, attrs: dict[str, Any]):
        self.path = path
        self.group = group
        self.attrs = attrs

    @classmethod
    def create(cls, path: Path, attrs: dict[str, Any]) -> DatasetWriter:
        """Create a new dataset directory; ``path`` must not exist."""
        import zarr

        if path.exists():
            raise DatasetError(
                path, "already exists; pass --resume to continue it or choose another output path"
            )
        attrs = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            **attrs,
            "completed_chunks": [],
            "chunk_stats": {},
            "complete": False,
        }
        try:
            group = zarr.open_group(str(path), mode="w-", attributes=attrs)
        except Exception as exc:
            raise DatasetError(path, f"cannot create ({exc})") from None
        writer = cls(path, group, attrs)
        writer._ensure_arrays()
        return writer

    @classmethod
    def resume(cls, path: Path, attrs: dict[str, Any]) -> DatasetWriter:
        """Reopen an existing dataset; every identity attribute must equal ``attrs``."""
        group = _open_group(path, "r+")
        old = dict(group.attrs)
        if old.get("format") != FORMAT:
            raise DatasetError(path, "cannot resume: not a multiarm-sca dataset")
        for key, what in IDENTITY_KEYS.items():
            if old.get(key) != attrs.get(key):
                mine, theirs = attrs.get(key), old.get(key)
                if key == "scene_fingerprint":
                    mine, theirs = (
                        f"'{attrs['scene']}' ({str(mine)[:12]})",
                        f"'{old.get('scene')}' ({str(theirs)[:12]})",
                    )
                raise DatasetError(
                    path, f"cannot resume: it was made with {what} {theirs}, not {mine}"
                )
        writer = cls(path, group, old)
        writer._ensure_arrays()
        return writer

    def _ensure_arrays(self) -> None:
        cs = self.attrs["chunk_size"]
        existing = set(self.group.array_keys())
        for name, (shape, dtype) in _array_specs(self.attrs).items():
            if name not in existing:
                self.group.create_array(
                    name, shape=shape, chunks=(cs, *shape[1:]), dtype=dtype, fill_value=0
                )

    @property
    def completed(self) -> set[int]:
        return set(self.attrs["completed_chunks"])

    def write_chunk(
        self,
        k: int,
        q: np.ndarray,
        label: np.ndarray,
        features: np.ndarray | None,
        stats: tuple[int, int],
        extra: dict[str, Any] | None = None,
        clearance: np.ndarray | None = None,
    ) -> None:
        """Write chunk k's rows, then mark it completed in the attributes (with ``extra``)."""
        a = self.attrs
        sl = chunk_rows(a["n"], a["chunk_size"], k)
        self.group["q"][sl] = q
        self.group["label"][sl] = label
        if a["features"]:
            self.group["features"][sl] = features
        if a.get("clearance"):
            if clearance is None:
                raise DatasetError(self.path, f"internal error: chunk {k} has no clearance")
            self.group["clearance"][sl] = clearance
        a["completed_chunks"] = sorted({*a["completed_chunks"], int(k)})
        a["chunk_stats"] = {**a["chunk_stats"], str(k): [int(stats[0]), int(stats[1])]}
        a.update(extra or {})
        self.group.attrs.update(
            {
                "completed_chunks": a["completed_chunks"],
                "chunk_stats": a["chunk_stats"],
                **(extra or {}),
            }
        )

    def finish(self, extra: dict[str, Any]) -> None:
        """Mark the dataset complete (all chunks written) with summary attributes."""
        a = self.attrs
        if len(a["completed_chunks"]) != a["n_chunks"]:
            raise DatasetError(self.path, "internal error: finishing with chunks missing")
        seen = sum(s[0] for s in a["chunk_stats"].values())
        seen_c = sum(s[1] for s in a["chunk_stats"].values())
        update = {
            **extra,
            "n_seen": seen,
            "base_collision_rate": seen_c / seen if seen else None,
            "complete": True,
        }
        a.update(update)
        self.group.attrs.update(update)
