"""Read the arrays of an ``.npz`` archive after checking, from the zip directory and the npy
headers alone, that none of them is implausibly large.

``np.load`` trusts both: a deflate bomb (a small file whose members inflate to gigabytes) is
inflated before anything can refuse it, and a header that declares a huge shape makes numpy
try to allocate it. Here every member's declared uncompressed size, and the byte count its
npy header implies, must agree with each other and stay under a limit before a single array
byte is read. A zip member also cannot inflate past its declared size (``zipfile`` stops
there and checks the CRC), so the limit holds for what is read.
"""

from __future__ import annotations

import math
import zipfile
import zlib
from pathlib import Path

import numpy as np

from multiarm_sca.runtime.errors import ModelFormatError

#: largest total uncompressed size of a model archive's members [bytes]: 512 MiB. A model of
#: 3000 basis vectors of 72 inputs stores 1.7 MB; this leaves room for far larger ones.
MAX_ARCHIVE_BYTES = 512 * 2**20
#: most members an archive may have (a model file has 15)
MAX_MEMBERS = 64
#: largest npy header [bytes] (numpy writes 64–128 bytes, format 2 allows up to 4 GiB)
MAX_HEADER_BYTES = 65536
#: what ``zipfile`` raises for a damaged archive: its own errors, the inflater's (zlib.error),
#: an unsupported compression method (NotImplementedError) or an encrypted member
#: (RuntimeError), besides OSError, EOFError and ValueError
ZIP_ERRORS = (
    OSError,
    EOFError,
    ValueError,
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    NotImplementedError,
    RuntimeError,
)


def _header(fh, name: str, path: Path) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """(shape, Fortran order, dtype, header length) of the npy member open as ``fh``."""
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(
                fh, max_header_size=MAX_HEADER_BYTES
            )
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(
                fh, max_header_size=MAX_HEADER_BYTES
            )
        else:
            raise ValueError(f"npy format version {version}")
    except (ValueError, OSError, EOFError, SyntaxError) as exc:  # the archive's own: below
        raise ModelFormatError(path, f"member '{name}' has no valid npy header ({exc})") from None
    if dtype.hasobject:
        raise ModelFormatError(
            path, f"member '{name}' holds Python objects (cannot read without pickle)"
        )
    return tuple(int(s) for s in shape), bool(fortran), dtype, fh.tell()


def read_npz_arrays(path: str | Path, max_bytes: int = MAX_ARCHIVE_BYTES) -> dict[str, np.ndarray]:
    """The arrays of the ``.npz`` archive ``path`` (name without ``.npy`` -> array), read
    only after the sizes of all members passed the checks of the module docstring.

    Raises:
        ModelFormatError: not a zip archive, too many members, a member that is not an npy
            array, sizes that disagree or exceed ``max_bytes`` [bytes], an unreadable member.
    """
    path = Path(path)
    try:
        zf = zipfile.ZipFile(path)
    except ZIP_ERRORS as exc:
        raise ModelFormatError(path, f"not a readable .npz archive: {exc}") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_MEMBERS:
            raise ModelFormatError(path, f"{len(infos)} archive members (at most {MAX_MEMBERS})")
        total = sum(i.file_size for i in infos)
        if total > max_bytes:
            raise ModelFormatError(
                path,
                f"archive members would inflate to {total / 2**20:.1f} MiB "
                f"(limit {max_bytes / 2**20:.0f} MiB): refused before reading",
            )
        arrays: dict[str, np.ndarray] = {}
        for info in infos:
            if not info.filename.endswith(".npy"):
                raise ModelFormatError(path, f"member '{info.filename}' is not an .npy array")
            name = info.filename[: -len(".npy")]
            try:
                with zf.open(info) as fh:
                    shape, fortran, dtype, header = _header(fh, name, path)
                    count = math.prod(shape)
                    nbytes = count * dtype.itemsize
                    if nbytes > max_bytes or nbytes != info.file_size - header:
                        raise ModelFormatError(
                            path,
                            f"member '{name}' declares shape {shape} of {dtype} "
                            f"({nbytes} bytes) but stores {info.file_size - header} bytes",
                        )
                    data = fh.read(nbytes)
            except ZIP_ERRORS as exc:
                if isinstance(exc, ModelFormatError):
                    raise
                raise ModelFormatError(
                    path, f"not a readable .npz archive: member '{name}': {exc}"
                ) from None
            if len(data) != nbytes:
                raise ModelFormatError(path, f"member '{name}' is truncated")
            flat = np.frombuffer(data, dtype=dtype, count=count)
            arr = flat.reshape(shape[::-1]).T if fortran else flat.reshape(shape)
            arrays[name] = np.array(arr)  # owns its memory, writeable
        return arrays
