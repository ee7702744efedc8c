"""Hypothesis strategies for inputs of every type (for ``step``, the near field and any other
public method that takes joint vectors or commands), and the oracle of what must be refused.

``of_every_type(base)`` draws a value of ``base`` (float arrays) and, half of the time, gives it
another type: a list, float32 or integers (real numbers: converted), or complex, booleans,
strings, object arrays, ``None`` entries, ragged nesting (refused).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import strategies as st

#: the variants of a float array and whether the project reads them as real numbers
VARIANTS = {
    "as is": True,
    "list": True,
    "float32": True,
    "int": True,
    "complex": False,
    "bool": False,
    "strings": False,
    "object": False,
    "None entry": False,
    "ragged": False,
}


def _variant(arr: np.ndarray, kind: str) -> Any:
    with np.errstate(all="ignore"):
        if kind == "as is":
            return arr
        if kind == "list":
            return arr.tolist()
        if kind == "float32":
            return arr.astype(np.float32)
        if kind == "int":
            return np.nan_to_num(arr, posinf=0.0, neginf=0.0).clip(-1e9, 1e9).astype(np.int64)
        if kind == "complex":
            return arr + 1j
        if kind == "bool":
            return arr > 0
        if kind == "strings":
            return arr.astype(str)
        if kind == "object":
            return arr.astype(object)
        if kind == "None entry":
            out = arr.astype(object).ravel().tolist() or [None]
            out[0] = None
            return out
    # ragged: a list of rows one of which is shorter (or a list holding a list and a number)
    rows = arr.reshape(len(arr), -1).tolist() if arr.ndim and len(arr) else [[0.0]]
    return [*rows, [0.0] * (len(rows[0]) + 1)] if rows[0] else [[0.0], 1.0, [1.0, 2.0]]


@st.composite
def of_every_type(draw, base: st.SearchStrategy[np.ndarray]) -> tuple[Any, bool]:
    """(a value of ``base`` in one of the types of :data:`VARIANTS`, whether its type is one
    of real numbers)."""
    arr = draw(base)
    kind = draw(st.sampled_from(list(VARIANTS))) if draw(st.booleans()) else "as is"
    return _variant(arr, kind), VARIANTS[kind]


def real_array(value: Any) -> np.ndarray | None:
    """The float64 array of ``value`` if its type is one of real numbers, else None (the
    oracle, written without the project's conversion)."""
    try:
        arr = np.asarray(value)
    except ValueError:
        return None
    if arr.dtype.kind not in "fiu":
        return None
    return arr.astype(np.float64)
