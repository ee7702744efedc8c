"""What the files of both model kinds share: the format name, the JSON of the metadata and the
checksum (hex SHA-256 over every other key, sorted by name, of ``name + array bytes + dtype +
shape``).

Both readers (:mod:`.model_file` for Γ, :mod:`.clearance_file` for the clearance kind) import
it; it imports neither of them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.runtime.errors import ModelFormatError

#: the ``format`` key of every model file
FORMAT = "multiarm-sca-gamma"


def json_default(obj: Any) -> Any:
    """``json.dumps``'s ``default`` for metadata: numpy scalars and arrays, paths."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def model_checksum(arrays: Mapping[str, np.ndarray]) -> str:
    """Hex SHA-256 over every key except ``checksum``, sorted by name, of
    ``name + array bytes + dtype + shape``."""
    h = hashlib.sha256()
    for name in sorted(k for k in arrays if k != "checksum"):
        a = np.asarray(arrays[name])  # tobytes() is C order; keep 0-d arrays 0-d
        h.update(name.encode())
        h.update(a.tobytes())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
    return h.hexdigest()


def verify_checksum(arrays: Mapping[str, np.ndarray], path: str | Path | None = None) -> None:
    """The stored ``checksum`` is a string equal to :func:`model_checksum` of the other arrays,
    or :class:`ModelFormatError`."""
    if "checksum" not in arrays:
        raise ModelFormatError(path, "missing key(s) checksum")
    c = arrays["checksum"]
    if c.dtype.kind != "U" or c.ndim != 0:
        raise ModelFormatError(
            path, f"'checksum' has dtype {c.dtype} and shape {c.shape}, expected a str scalar"
        )
    actual = model_checksum(arrays)
    if str(c) != actual:
        raise ModelFormatError(
            path,
            f"checksum mismatch (stored {str(c)[:12]}…, content {actual[:12]}…): corrupted file",
        )
