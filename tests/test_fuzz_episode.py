"""Fuzzing the episode reader (``view --episode``, :func:`multiarm_sca.sim.episode.
read_episode_file`): whatever the file holds (random bytes, a real episode truncated or with
flipped bytes, a real episode with one array replaced by a random one) the reader returns the
checked arrays or raises :class:`EpisodeFileError`, never another exception.

The default run draws 300 files (100 per strategy and 0 for the byte flips' share beyond);
``pytest -m slow`` draws 10 000 per strategy.
"""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from _episode_helpers import synthetic_record
from multiarm_sca.sim.episode import (
    EPISODE_KEYS,
    SCENE_KEYS,
    EpisodeFileError,
    episode_arrays,
    read_episode_file,
)

FAST = settings(
    max_examples=100, deadline=None, suppress_health_check=list(HealthCheck), database=None
)
SLOW = settings(
    max_examples=10_000, deadline=None, suppress_health_check=list(HealthCheck), database=None
)


def npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


@pytest.fixture(scope="module")
def real(panda_pair):
    arrays = episode_arrays(synthetic_record(panda_pair))
    return arrays, npz_bytes(arrays)


def _read(tmp_path_factory, data: bytes, scene):
    path = tmp_path_factory.mktemp("fuzz") / "swap-0-sca.npz"
    path.write_bytes(data)
    try:
        return read_episode_file(path, scene)
    except EpisodeFileError as exc:
        assert "\n" not in str(exc)  # one line
        return None


def test_the_real_file_reads(tmp_path_factory, real, panda_pair):
    arrays, data = real
    out = _read(tmp_path_factory, data, panda_pair)
    assert out is not None and out["q"].shape == arrays["q"].shape


# --- the strategies ---------------------------------------------------------------------

KEYS = (*EPISODE_KEYS, *SCENE_KEYS)
DTYPES = st.sampled_from(
    [np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex128, np.dtype("U4")]
)
ARRAYS = DTYPES.flatmap(
    lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=16))
)


def _random_bytes(tmp_path_factory, panda_pair, data: bytes) -> None:
    assert _read(tmp_path_factory, data, panda_pair) is None


def _truncated_or_flipped(tmp_path_factory, panda_pair, real, cut: int, flips) -> None:
    _, data = real
    b = bytearray(data[: max(0, min(cut, len(data)))] if cut < len(data) else data)
    for pos, value in flips:
        if b:
            b[pos % len(b)] = value
    _read(tmp_path_factory, bytes(b), panda_pair)


def _one_array_replaced(tmp_path_factory, panda_pair, real, key: str, value) -> None:
    arrays, _ = real
    _read(tmp_path_factory, npz_bytes({**arrays, key: value}), panda_pair)


BYTES = st.binary(min_size=0, max_size=4096) | st.builds(
    lambda tail: b"PK\x03\x04" + tail, st.binary(max_size=2048)
)
CUTS = st.integers(min_value=0, max_value=1 << 16)
FLIPS = st.lists(st.tuples(st.integers(0, 1 << 16), st.integers(0, 255)), max_size=6)


@FAST
@given(data=BYTES)
def test_random_bytes_are_refused(tmp_path_factory, panda_pair, data):
    _random_bytes(tmp_path_factory, panda_pair, data)


@FAST
@given(cut=CUTS, flips=FLIPS)
def test_truncated_or_flipped_files_are_refused_or_read(
    tmp_path_factory, panda_pair, real, cut, flips
):
    _truncated_or_flipped(tmp_path_factory, panda_pair, real, cut, flips)


@FAST
@given(key=st.sampled_from(KEYS), value=ARRAYS)
def test_a_random_array_in_a_real_file_is_refused_or_read(
    tmp_path_factory, panda_pair, real, key, value
):
    _one_array_replaced(tmp_path_factory, panda_pair, real, key, value)


@pytest.mark.slow
@SLOW
@given(data=BYTES)
def test_random_bytes_are_refused_10k(tmp_path_factory, panda_pair, data):
    _random_bytes(tmp_path_factory, panda_pair, data)


@pytest.mark.slow
@SLOW
@given(cut=CUTS, flips=FLIPS)
def test_truncated_or_flipped_files_10k(tmp_path_factory, panda_pair, real, cut, flips):
    _truncated_or_flipped(tmp_path_factory, panda_pair, real, cut, flips)


@pytest.mark.slow
@SLOW
@given(key=st.sampled_from(KEYS), value=ARRAYS)
def test_a_random_array_in_a_real_file_10k(tmp_path_factory, panda_pair, real, key, value):
    _one_array_replaced(tmp_path_factory, panda_pair, real, key, value)


def test_a_zip_that_is_no_npz_is_refused(tmp_path, panda_pair):
    path = tmp_path / "x.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("q.txt", "hello")
    with pytest.raises(EpisodeFileError, match="not a readable episode file"):
        read_episode_file(path, panda_pair)
