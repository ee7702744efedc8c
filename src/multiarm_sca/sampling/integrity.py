"""Per-chunk checksums of a dataset, and the check of each stored chunk against them.

zarr's zstd codec carries no checksum here, and a chunk file that is missing reads as the
fill value (zeros): without a check a deleted label chunk reads as 0 (counted as free) and a
flipped byte in a q chunk changes a row silently. The writer records, with each finished
chunk, a BLAKE2b digest of every array's block as stored (dtype, shape and bytes); a reader
recomputes it for every chunk it reads and refuses a chunk that is missing, unreadable or
different, naming the array, the chunk and its rows.

The digests live in the group attribute ``chunk_checksums``: ``{str(k): {array: hex}}``,
written in the same attribute update that marks chunk k completed. Datasets written before
the digests existed have no entry: their chunks are checked for presence and readability only.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: group attribute holding the digests
CHECKSUMS = "chunk_checksums"
#: the expected digest of a completed chunk that has no entry in a dataset with digests
NO_CHECKSUM = "none"
#: the values each array may hold (checked on every read, as the digests)
LABEL_VALUES = (-1, 1)


def block_checksum(block: np.ndarray) -> str:
    """Hex BLAKE2b-128 of a block's dtype, shape and C-order bytes."""
    a = np.ascontiguousarray(block)
    h = hashlib.blake2b(digest_size=16)
    h.update(str(a.dtype).encode())
    h.update(str(a.shape).encode())
    h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class ChunkProblem:
    """One bad chunk of one array.

    Attributes:
        chunk: dataset chunk index k.
        array: array name (q, label, features...).
        rows: (first, end) rows of the chunk.
        kind: ``missing`` (no chunk file), ``unreadable`` (the codec fails), ``damaged``
            (the content differs from its checksum), ``unchecked`` (a completed chunk without
            a checksum) or ``invalid`` (values an array cannot hold, e.g. a label 2).
        detail: the reader's message for ``unreadable``.
    """

    chunk: int
    array: str
    rows: tuple[int, int]
    kind: str
    detail: str = ""

    def __str__(self) -> str:
        extra = f" ({self.detail})" if self.detail else ""
        return (
            f"chunk {self.chunk} of '{self.array}' (rows {self.rows[0]}–{self.rows[1] - 1}) is "
            f"{self.kind}{extra}"
        )


def chunk_file(root: Path, array, name: str, k: int) -> Path:
    """Path of the file holding chunk k (row chunk k, first column chunk) of ``array``."""
    coords = (k,) + (0,) * (array.ndim - 1)
    key = array.metadata.chunk_key_encoding.encode_chunk_key(coords)
    return root / name / key


def read_checked(
    root: Path, array, name: str, k: int, rows: slice, expected: str | None
) -> tuple[np.ndarray | None, ChunkProblem | None]:
    """Read rows ``rows`` (chunk k) of ``array`` and check them against the digest
    ``expected`` (None: presence and readability only). Returns (block or None, problem or
    None)."""
    span = (int(rows.start), int(rows.stop))
    try:
        block = array[rows]
    except Exception as exc:  # the codecs raise several types for a corrupted chunk
        return None, ChunkProblem(k, name, span, "unreadable", f"{type(exc).__name__}: {exc}")
    if expected is not None and block_checksum(block) == expected:
        return block, _invalid(block, name, k, span)
    if not chunk_file(root, array, name, k).is_file():
        # zarr stores no file for a block equal to the fill value: missing only if it differs
        return block, ChunkProblem(k, name, span, "missing")
    if expected is None:
        return block, _invalid(block, name, k, span)
    if expected == NO_CHECKSUM:
        return block, ChunkProblem(k, name, span, "unchecked", "no checksum recorded")
    return block, ChunkProblem(k, name, span, "damaged", "checksum mismatch")


def _invalid(block: np.ndarray, name: str, k: int, span: tuple[int, int]) -> ChunkProblem | None:
    """A problem if the block holds values its array cannot (labels other than ±1)."""
    if name == "label":
        bad = np.unique(block[~np.isin(block, LABEL_VALUES)])
        if bad.size:
            values = ", ".join(str(int(v)) for v in bad[:5])
            return ChunkProblem(k, name, span, "invalid", f"labels other than -1 and +1: {values}")
    return None
