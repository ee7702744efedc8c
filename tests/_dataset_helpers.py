"""Helpers shared by the sampling and dataset tests."""

from pathlib import Path

import numpy as np

from multiarm_sca.sampling import open_dataset

DATA = Path(__file__).parent / "data"
BOXES = DATA / "two_boxes.toml"


def assert_same_dataset(a_path, b_path) -> None:
    """Both datasets complete with identical arrays and identical defining attributes."""
    a, b = open_dataset(a_path), open_dataset(b_path)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.label, b.label)
    if a.features is None:
        assert b.features is None
    else:
        np.testing.assert_array_equal(a.features, b.features)
    for key in (
        "scene_fingerprint",
        "sampler",
        "sampler_settings",
        "seed",
        "n",
        "chunk_size",
        "chunk_stats",
        "base_collision_rate",
        "completed_chunks",
    ):
        assert a.attrs[key] == b.attrs[key], key


def tree_snapshot(path: Path) -> dict[str, bytes]:
    """Contents of every file under ``path`` (to prove nothing was overwritten)."""
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }
