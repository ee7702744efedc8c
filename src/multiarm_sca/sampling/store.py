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

Integrity: ``chunk_checksums`` holds a digest of every array's block of every completed chunk
(:mod:`.integrity`); every read checks the chunks it reads and refuses a missing, unreadable
or damaged one, :meth:`Dataset.verify` checks them all, and resuming remakes the bad ones.
One writer at a time: a writer holds an exclusive lock on the dataset directory (``flock``),
and a new dataset's directory is created with an exclusive ``mkdir``.
"""

from __future__ import annotations

import errno
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.sampling.errors import DatasetError
from multiarm_sca.sampling.integrity import (
    CHECKSUMS,
    NO_CHECKSUM,
    ChunkProblem,
    block_checksum,
    read_checked,
)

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
    _check_progress(path, attrs)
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


def _check_progress(path: Path, attrs: dict[str, Any]) -> None:
    """The size and progress attributes agree with each other: n, chunk_size and n_chunks,
    completed_chunks within range and without repeats, chunk_checksums a table."""

    def bad(what: str) -> DatasetError:
        return DatasetError(path, f"corrupted metadata: {what}")

    n, cs, n_ch = attrs["n"], attrs["chunk_size"], attrs["n_chunks"]
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (n, cs, n_ch)):
        raise bad(f"n, chunk_size and n_chunks must be integers, got {n!r}, {cs!r}, {n_ch!r}")
    if n < 1 or cs < 1 or n_ch != n_chunks(n, cs):
        raise bad(f"n_chunks {n_ch} does not fit n = {n} rows in chunks of {cs}")
    done = attrs.get("completed_chunks", [])
    if not isinstance(done, list) or not all(
        isinstance(k, int) and not isinstance(k, bool) for k in done
    ):
        raise bad(f"completed_chunks must be a list of chunk indices, got {done!r:.80}")
    out = sorted({k for k in done if not 0 <= k < n_ch})
    if out:
        raise bad(
            f"completed_chunks lists chunk(s) {out[:5]}, the dataset has {n_ch} (0–{n_ch - 1})"
        )
    if len(set(done)) != len(done):
        raise bad("completed_chunks lists a chunk twice")
    if CHECKSUMS in attrs and not isinstance(attrs[CHECKSUMS], dict):
        raise bad(f"{CHECKSUMS} must be a table of chunk digests, got {attrs[CHECKSUMS]!r:.40}")


REMAKE_HINT = "remake it with `multiarm-sca dataset generate ... --resume` (same arguments)"


def _checked_arrays(group, attrs: dict[str, Any]) -> list[str]:
    """The arrays a chunk check covers: the dataset's own and any other row-chunked array of
    the group (an array added by a later version is checked too)."""
    names = list(_array_specs(attrs))
    n, cs = int(attrs["n"]), int(attrs["chunk_size"])
    for name in sorted(group.array_keys()):
        arr = group[name]
        if name not in names and arr.shape[:1] == (n,) and arr.chunks[:1] == (cs,):
            names.append(name)
    return names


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
        """(N, n_active) float32 joint vectors, scene order [rad or m] (read on first use,
        every chunk checked)."""
        return self._read_array("q")

    @cached_property
    def label(self) -> np.ndarray:
        """(N,) int8 labels, +1 free / −1 collided (every chunk checked)."""
        return self._read_array("label")

    @property
    def has_clearance(self) -> bool:
        """Whether the dataset stores the exact clearance."""
        return bool(self.attrs.get("clearance"))

    @cached_property
    def clearance(self) -> np.ndarray | None:
        """(N,) float32 exact signed clearance [m] clipped at ``attrs['clearance_cap']``, or
        None if the dataset has none."""
        return self._read_array("clearance") if self.has_clearance else None

    @cached_property
    def features(self) -> np.ndarray | None:
        """(N, n_features) float32 φ(q), or None if the dataset has no features."""
        return self._read_array("features") if self.attrs["features"] else None

    @property
    def checked_chunks(self) -> set[int]:
        """The chunks whose data must be present and intact: all of a complete dataset, the
        completed ones of an incomplete one."""
        n_ch = int(self.attrs["n_chunks"])
        return set(range(n_ch)) if self.complete else set(self.attrs.get("completed_chunks", []))

    def _read_chunk(self, name: str, k: int) -> np.ndarray:
        """Rows of chunk k of array ``name``, checked if the chunk is completed."""
        a = self.attrs
        sl = chunk_rows(self.n, int(a["chunk_size"]), k)
        arr = self._group[name]
        if k not in self.checked_chunks:
            return arr[sl]
        block, problem = read_checked(self.path, arr, name, k, sl, self._expected(k, name))
        if problem is not None:
            raise DatasetError(self.path, f"{problem}; {REMAKE_HINT}")
        assert block is not None
        return block

    def _read_array(self, name: str) -> np.ndarray:
        arr = self._group[name]
        out = np.empty(arr.shape, dtype=arr.dtype)
        cs = int(self.attrs["chunk_size"])
        for k in range(int(self.attrs["n_chunks"])):
            out[chunk_rows(self.n, cs, k)] = self._read_chunk(name, k)
        return out

    def verify(self) -> list[ChunkProblem]:
        """Check every chunk that must be intact (:attr:`checked_chunks`) of every array:
        present, readable and equal to its checksum. Returns the problems (empty: intact)."""
        a = self.attrs
        cs = int(a["chunk_size"])
        problems = []
        for k in sorted(self.checked_chunks):
            sl = chunk_rows(self.n, cs, k)
            for name in _checked_arrays(self._group, a):
                expected = self._expected(k, name)
                _, problem = read_checked(self.path, self._group[name], name, k, sl, expected)
                if problem is not None:
                    problems.append(problem)
        return problems

    def _expected(self, k: int, name: str) -> str | None:
        """The digest of chunk k of ``name``; None for a dataset written before the digests
        (no ``chunk_checksums`` attribute). A dataset that has them must have one for every
        completed chunk of its own arrays: a missing entry reads as
        :data:`~.integrity.NO_CHECKSUM`, which no block matches (reported ``unchecked``)."""
        if CHECKSUMS not in self.attrs:
            return None
        entry = self.attrs[CHECKSUMS].get(str(k))
        digest = entry.get(name) if isinstance(entry, dict) else None
        if digest is None and name in _array_specs(self.attrs):
            return NO_CHECKSUM
        return digest

    def iter_chunks(
        self, rows: int | None = None
    ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
        """Yield ``(q, label, features or None)`` numpy blocks of ``rows`` rows (default the
        store's chunk size; the last block may be shorter), in row order. Every stored chunk
        read is checked (a missing or damaged one raises :class:`DatasetError`)."""
        cs = int(self.attrs["chunk_size"])
        rows = int(rows or cs)
        if rows <= 0:
            raise DatasetError(self.path, f"iter_chunks needs rows > 0, got {rows}")
        names = ["q", "label"] + (["features"] if self.attrs["features"] else [])
        pending: dict[str, list[np.ndarray]] = {name: [] for name in names}
        have = 0
        for k in range(int(self.attrs["n_chunks"])):
            for name in names:
                pending[name].append(self._read_chunk(name, k))
            have += len(pending["label"][-1])
            last = k == int(self.attrs["n_chunks"]) - 1
            while have >= rows or (last and have > 0):
                take = min(rows, have)
                out = {}
                for name in names:
                    joined = (
                        np.concatenate(pending[name])
                        if len(pending[name]) > 1
                        else (pending[name][0])
                    )
                    out[name], rest = joined[:take], joined[take:]
                    pending[name] = [rest] if len(rest) else []
                have -= take
                yield out["q"], out["label"], out.get("features")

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
        problems = self.verify()
        bad = sorted({p.chunk for p in problems})
        status = "complete" if self.complete else "INCOMPLETE"
        if problems:
            status = f"DAMAGED ({len(bad)} chunk(s) missing or damaged; {REMAKE_HINT})"
        lines = [
            f"dataset     {self.path}",
            f"status      {status} ({done}/{a['n_chunks']} chunks of {a['chunk_size']} rows)",
            f"rows        {self.n}   q {a['n_active']} joints"
            + (f"   features {a['n_features']}" if a["features"] else "   no features")
            + (f"   clearance (cap {a['clearance_cap']} m)" if a.get("clearance") else ""),
            f"scene       {a['scene']}  fingerprint {a['scene_fingerprint']}",
            f"sampler     {a['sampler']} {a['sampler_settings']}   seed {a['seed']}"
            + (f"   arm pair {a['arm_pair']}" if a.get("arm_pair") else ""),
        ]
        lines += [f"problem     {p}" for p in problems]
        if self.complete and not problems:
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


def _lock_directory(path: Path) -> int:
    """An exclusive, non-blocking ``flock`` on the directory ``path``; returns its fd (the
    lock lasts until the fd is closed or the process ends, however it ends)."""
    import fcntl

    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise DatasetError(
            path,
            "is being written by another process (its lock is held): wait for that run to end, "
            "or choose another output path",
        ) from None
    return fd


def _remove_empty_incomplete(path: Path) -> bool:
    """Remove ``path`` if it is a dataset that a run left without any finished chunk (killed
    before its first chunk) and that no process is writing; True if removed. Such a store
    holds no data, and a new run with the same --out replaces it instead of refusing."""
    import logging

    if not (path / "zarr.json").is_file():
        return False
    try:
        group = _open_group(path, "r")
        attrs = dict(group.attrs)
    except DatasetError:
        return False
    if attrs.get("format") != FORMAT or attrs.get("complete") or attrs.get("completed_chunks"):
        return False
    fd = _lock_directory(path)  # raises if another process writes it
    try:
        shutil.rmtree(path)
    except OSError:
        return False
    finally:
        os.close(fd)
    logging.getLogger(__name__).warning(
        "dataset %s: replacing the incomplete dataset left there with no finished chunk", path
    )
    return True


def _write_failed(path: Path, what: str, exc: OSError, n_done: int) -> DatasetError:
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENOSPC:
        reason = "no space left on device"
    return DatasetError(
        path,
        f"cannot write {what} ({reason}); the {n_done} chunk(s) finished before are kept: "
        "fix this and finish it with `multiarm-sca dataset generate ... --resume`",
    )


class DatasetWriter:
    """Creates or resumes a dataset and records finished chunks. One writer per dataset: it
    holds the directory's lock until :meth:`close` (or the end of the process).

    Attributes:
        created: this writer created the directory (it did not exist before).
        remade: chunks found missing or damaged on resume, dropped to be made again.
    """

    def __init__(self, path: Path, group, attrs: dict[str, Any], lock_fd: int, created: bool):
        self.path = path
        self.group = group
        self.attrs = attrs
        self.created = created
        self.remade: list[int] = []
        self._lock_fd: int | None = lock_fd

    def close(self) -> None:
        """Release the directory's lock."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def discard(self) -> None:
        """Remove the directory this writer created, if no chunk was finished in it (a run
        that failed before writing any data leaves nothing behind)."""
        self.close()
        if self.created and not self.attrs["completed_chunks"]:
            shutil.rmtree(self.path, ignore_errors=True)

    @classmethod
    def create(cls, path: Path, attrs: dict[str, Any]) -> DatasetWriter:
        """Create a new dataset directory; ``path`` must not exist (an exclusive ``mkdir``:
        of two runs that create the same path at once, one fails)."""
        import zarr

        exists = DatasetError(
            path, "already exists; pass --resume to continue it or choose another output path"
        )
        if path.exists() and not _remove_empty_incomplete(path):
            raise exists
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            os.mkdir(path)
        except FileExistsError:
            raise exists from None
        except OSError as exc:
            raise DatasetError(path, f"cannot create ({exc.strerror or exc})") from None
        fd = _lock_directory(path)
        attrs = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            **attrs,
            "completed_chunks": [],
            "chunk_stats": {},
            CHECKSUMS: {},
            "complete": False,
        }
        try:
            group = zarr.open_group(str(path), mode="w-", attributes=attrs)
            writer = cls(path, group, attrs, fd, created=True)
            writer._ensure_arrays()
        except Exception as exc:
            os.close(fd)
            shutil.rmtree(path, ignore_errors=True)
            if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
                raise DatasetError(path, "cannot create (no space left on device)") from None
            raise DatasetError(path, f"cannot create ({exc})") from None
        return writer

    @classmethod
    def resume(cls, path: Path, attrs: dict[str, Any]) -> DatasetWriter:
        """Reopen an existing dataset; every identity attribute must equal ``attrs``. Chunks
        that are missing, unreadable or damaged are dropped from the completed ones (listed in
        :attr:`remade`), so that the run makes them again."""
        if not path.is_dir():
            _open_group(path, "r+")  # raises the right error
        fd = _lock_directory(path)
        try:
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
            legacy = CHECKSUMS not in old  # written before the digests
            writer = cls(path, group, old, fd, created=False)
            writer._ensure_arrays()
            writer._drop_damaged()
            if legacy:
                writer._adopt_checksums()
        except BaseException:
            os.close(fd)
            raise
        return writer

    def _drop_damaged(self) -> None:
        """Forget the chunks that fail :meth:`Dataset.verify`."""
        problems = Dataset(self.path, dict(self.attrs), self.group).verify()
        bad = sorted({p.chunk for p in problems})
        if not bad:
            return
        a = self.attrs
        keep = [k for k in a["completed_chunks"] if k not in bad]
        if a.get("complete"):
            keep = [k for k in range(int(a["n_chunks"])) if k not in bad]
        update = {
            "completed_chunks": keep,
            "chunk_stats": {k: v for k, v in a["chunk_stats"].items() if int(k) not in bad},
            CHECKSUMS: {k: v for k, v in a.get(CHECKSUMS, {}).items() if int(k) not in bad},
            "complete": False,
        }
        try:
            self.group.update_attributes(update)  # one atomic write of zarr.json
        except OSError as exc:
            raise _write_failed(self.path, "the attributes", exc, len(keep)) from None
        a.update(update)
        self.remade = bad

    def _adopt_checksums(self) -> None:
        """Record the digests of the completed chunks of a dataset written before digests
        existed (checked for presence and readability just before), so that the chunks this
        run adds and the old ones are checked alike."""
        a = self.attrs
        ds = Dataset(self.path, dict(a), self.group)
        sums = {}
        for k in sorted(ds.checked_chunks):
            sl = chunk_rows(self.n_rows, int(a["chunk_size"]), k)
            sums[str(k)] = {name: block_checksum(self.group[name][sl]) for name in _array_specs(a)}
        try:
            self.group.update_attributes({CHECKSUMS: sums})
        except OSError as exc:
            raise _write_failed(self.path, "the attributes", exc, len(sums)) from None
        a[CHECKSUMS] = sums

    @property
    def n_rows(self) -> int:
        return int(self.attrs["n"])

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
        """Write chunk k's rows, then mark it completed in the attributes (with ``extra``),
        together with the checksum of every array's block as stored.

        Raises:
            DatasetError: a write failed (e.g. a full disk); chunk k stays not completed.
        """
        a = self.attrs
        sl = chunk_rows(a["n"], a["chunk_size"], k)
        blocks: dict[str, np.ndarray | None] = {"q": q, "label": label}
        if a["features"]:
            blocks["features"] = features
        if a.get("clearance"):
            if clearance is None:
                raise DatasetError(self.path, f"internal error: chunk {k} has no clearance")
            blocks["clearance"] = clearance
        sums = {}
        try:
            for name, block in blocks.items():
                arr = self.group[name]
                stored = np.asarray(block, dtype=arr.dtype)
                arr[sl] = stored
                sums[name] = block_checksum(stored)
            update = {
                "completed_chunks": sorted({*a["completed_chunks"], int(k)}),
                "chunk_stats": {**a["chunk_stats"], str(k): [int(stats[0]), int(stats[1])]},
                CHECKSUMS: {**a.get(CHECKSUMS, {}), str(k): sums},
                **(extra or {}),
            }
            self.group.update_attributes(update)  # one atomic write of zarr.json
        except OSError as exc:
            raise _write_failed(self.path, f"chunk {k}", exc, len(a["completed_chunks"])) from None
        a.update(update)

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
        try:
            self.group.update_attributes(update)  # one atomic write of zarr.json
        except OSError as exc:
            raise _write_failed(
                self.path, "the attributes", exc, len(a["completed_chunks"])
            ) from None
        a.update(update)
