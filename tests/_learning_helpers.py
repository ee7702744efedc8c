"""Small datasets and models shared by the learning tests."""

from pathlib import Path

from multiarm_sca.cli import main


def make_dataset(path: Path, sampler: str, n: int, seed: int, features: bool = True) -> Path:
    args = ["dataset", "generate", "--sampler", sampler, "--n", str(n), "--out", str(path)]
    args += ["--seed", str(seed), "--workers", "1", "--quiet"]
    assert main([*args, "--features"] if features else args) == 0
    return path
