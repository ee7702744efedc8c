"""Small datasets shared by the learning tests (session fixtures: generated once)."""

from pathlib import Path

import numpy as np
import pytest

from multiarm_sca.cli import main


def make_dataset(path: Path, sampler: str, n: int, seed: int, features: bool = True) -> Path:
    args = ["dataset", "generate", "--sampler", sampler, "--n", str(n), "--out", str(path)]
    args += ["--seed", str(seed), "--workers", "1", "--quiet"]
    assert main([*args, "--features"] if features else args) == 0
    return path


@pytest.fixture(scope="session")
def balanced_4k(tmp_path_factory) -> Path:
    """4000 balanced panda-pair rows with features."""
    return make_dataset(tmp_path_factory.mktemp("learn") / "b4k.zarr", "balanced", 4000, 11)


def near_surface_clearance(scene, seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n near-surface configurations of ``scene`` and their exact clearance [m] (cap 0.2 m)."""
    from multiarm_sca.sampling import NearSurfaceSampler, make_chunk

    _, q, _, _, _, clr = make_chunk(
        scene, NearSurfaceSampler(sigma=0.05), seed, 0, n, clearance_cap=0.2
    )
    return np.asarray(q, dtype=float), np.asarray(clr, dtype=float)


def fit_small_clearance(scene, Q: np.ndarray):
    """A small learned clearance of the arms left and right fitted on the first 200 rows."""
    from multiarm_sca.learning.clearance import fit_clearance

    return fit_clearance(scene, Q[:200], ("left", "right"), cap=0.2, n_basis=4, seed=0)
