"""Small datasets shared by the learning tests (session fixtures: generated once)."""

from pathlib import Path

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
