"""The models shipped as package data: loadable by name, recording what made them, and
re-derived at small scale by the commands they record."""

from __future__ import annotations

import shlex

import pytest

from multiarm_sca.runtime import (
    ModelFormatError,
    load_model,
    read_model_file,
    shipped_model_names,
    shipped_model_path,
    shipped_models,
)
from multiarm_sca.scene import load_scene

EXPECTED = {
    "panda-pair": ["panda-pair"],
    "baxter": ["baxter"],
    "panda-trio": ["panda-trio-a-b", "panda-trio-a-c", "panda-trio-b-c"],
}


@pytest.mark.parametrize("scene_name", sorted(EXPECTED))
def test_every_built_in_scene_has_calibrated_shipped_models(scene_name):
    scene = load_scene(scene_name)
    models = shipped_models(scene)
    assert [m.path.stem for m in models] == EXPECTED[scene_name]
    pairs = {tuple(sorted(m.pair)) for m in models}
    assert len(pairs) == len(models) == len(scene.arms) * (len(scene.arms) - 1) // 2
    for m in models:
        meta = m.model_file.metadata
        assert meta["command"].startswith("multiarm-sca train --dataset ")
        assert meta["dataset_command"].startswith(
            f"multiarm-sca dataset generate --scene {scene_name} --sampler balanced "
        )
        assert f"--seed {meta['dataset_seed']} " in meta["dataset_command"]
        assert meta["calibration"]["target"] == 0.001 and m.model_file.offset > 0
        assert meta["metrics"]["calibrated"]["missed_collision_rate"] <= 0.005
        assert m.path.stat().st_size < 2_000_000 and m.n_support <= 2000


def test_shipped_names_work_where_paths_do(panda_pair):
    by_name = load_model("panda-pair", panda_pair)
    by_path = load_model(shipped_model_path("panda-pair"), panda_pair)
    q = panda_pair.home.copy()
    q[[0, 7]] += 0.6  # joint 1 of both arms turned: the hands apart
    assert by_name.gamma(q) == by_path.gamma(q) > 1.0
    assert set(EXPECTED["panda-trio"]) < set(shipped_model_names())
    with pytest.raises(ModelFormatError, match="its pairs are panda-trio-a-b"):
        load_model("panda-trio", load_scene("panda-trio"))
    with pytest.raises(ModelFormatError, match="no such file"):
        load_model("models/absent.npz", panda_pair)
    with pytest.raises(ModelFormatError, match="baxter"):
        load_model("baxter", panda_pair)


def _option(argv: list[str], name: str, value: str | None) -> list[str]:
    """argv with the value of ``name`` replaced (``None``: the option and its value removed)."""
    i = argv.index(name)
    return argv[:i] + argv[i + 2 :] if value is None else [*argv[: i + 1], value, *argv[i + 2 :]]


def test_the_recorded_commands_re_derive_the_panda_pair_model_at_small_scale(tmp_path):
    """The shipped model's own dataset and train commands, with 12 000 instead of 300 000 rows,
    give a model of comparable accuracy on a fresh balanced test set."""
    from multiarm_sca.cli import main
    from multiarm_sca.learning.evaluation import evaluate_models

    shipped = read_model_file(shipped_model_path("panda-pair")).metadata
    gen = shlex.split(shipped["dataset_command"])[1:]
    gen = _option(_option(_option(gen, "--n", "12000"), "--chunk-size", None), "--out", None)
    train_set = tmp_path / "train.zarr"
    assert main([*gen, "--out", str(train_set), "-q"]) == 0
    test = ["dataset", "generate", "--scene", "panda-pair", "--sampler", "balanced"]
    test_set = tmp_path / "test.zarr"
    assert main([*test, "--n", "3000", "--seed", "9001", "--out", str(test_set), "-q"]) == 0
    train = shlex.split(shipped["command"])[1:]
    small = tmp_path / "small.npz"
    train = _option(_option(train, "--dataset", str(train_set)), "--out", str(small))
    assert main(train) == 0
    meta = read_model_file(small).metadata
    assert meta["dataset_seed"] == shipped["dataset_seed"] and meta["n_train"] < 12000
    report = evaluate_models([str(shipped_model_path("panda-pair")), str(small)], [str(test_set)])
    results = [next(iter(m["metrics"].values())) for m in report.to_json()["models"]]
    acc = [r["accuracy"] for r in results]
    missed = [r["missed_collision_rate"] for r in results]
    assert acc[0] > 0.98 and acc[1] > acc[0] - 0.04, acc
    assert missed[1] < 0.03, missed
