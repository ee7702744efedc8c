"""Inputs validated where they enter: CLI numbers (usage errors), output paths checked before
the work, scene values (NaN, limits), model archives that would inflate implausibly."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from _dataset_helpers import BOXES
from _runtime_helpers import synthetic_model_file
from multiarm_sca.cli import main
from multiarm_sca.runtime import ModelFormatError, read_model_file, save_model
from multiarm_sca.scene import load_scene
from multiarm_sca.scene.errors import SceneError

PANDA_TOML = Path(__file__).parents[1] / "src/multiarm_sca/scene/scenes/panda-pair.toml"


# ---------------------------------------------------------------- CLI numbers
USAGE_CASES = [
    (["train", "--dataset", "d", "--out", "m.npz", "--max-points", "-5"], "--max-points"),
    (["train", "--dataset", "d", "--out", "m.npz", "--calibration-fraction", "-0.5"], "fraction"),
    (["train", "--dataset", "d", "--out", "m.npz", "--gamma", "nan"], "--gamma"),
    (["train", "--dataset", "d", "--out", "m.npz", "--C", "inf"], "--C"),
    (["train", "--dataset", "d", "--out", "m.npz", "--budget", "0"], "--budget"),
    (["evaluate", "--model", "m", "--dataset", "d", "--max-points", "-3"], "--max-points"),
    (["evaluate", "--model", "m", "--dataset", "d", "--max-points", "0"], "--max-points"),
    (["simulate", "--no-sca", "--duration", "0"], "--duration"),
    (["simulate", "--no-sca", "--dt", "-0.002"], "--dt"),
    (["dataset", "generate", "--n", "10", "--out", "x", "--seed", "-1"], "--seed"),
    (["dataset", "generate", "--out", "x", "--n", "2.5"], "--n"),
]


@pytest.mark.parametrize(("argv", "option"), USAGE_CASES, ids=lambda v: " ".join(v[-2:]))
def test_bad_numbers_are_usage_errors(capsys, argv, option):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert f"argument {option}" in last or option in last, last
    assert f"got '{argv[-1]}'" in last


def test_counts_accept_scientific_notation():
    from multiarm_sca.commands.arguments import count

    assert count("5.4e6") == 5_400_000 and count("1000") == 1000
    import argparse

    with pytest.raises(argparse.ArgumentTypeError):
        count("1e-3")


def test_library_checks_the_same_settings():
    from multiarm_sca.learning.data import DataRequest
    from multiarm_sca.learning.errors import TrainingDataError
    from multiarm_sca.learning.workflow import _check_settings

    with pytest.raises(TrainingDataError, match="max_points must be a positive integer, got 0"):
        DataRequest(max_points=0)
    with pytest.raises(TrainingDataError, match="gamma must be a finite number > 0, got nan"):
        _check_settings(10, float("nan"), None, 0.001, 0.05, 0.02)
    with pytest.raises(TrainingDataError, match="C must be a finite number > 0, got inf"):
        _check_settings(10, None, float("inf"), 0.001, 0.05, 0.02)
    with pytest.raises(TrainingDataError, match="calibration_fraction must be in"):
        _check_settings(10, None, None, 0.001, -0.5, 0.02)


# ---------------------------------------------------------------- output paths
@pytest.fixture(scope="module")
def small_set(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("val") / "b.zarr"
    argv = ["dataset", "generate", "--scene", str(BOXES), "--sampler", "balanced", "--n", "400"]
    assert main([*argv, "--out", str(out), "--workers", "1", "--quiet"]) == 0
    return out


def _one_line_error(capsys, argv) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def test_unwritable_model_path_fails_before_training(small_set, tmp_path, capsys, monkeypatch):
    import multiarm_sca.learning.workflow as wf

    fitted = []
    monkeypatch.setattr(wf, "BudgetedSVC", lambda **kw: fitted.append(kw))
    blocker = tmp_path / "file.txt"
    blocker.write_text("keep")
    argv = ["train", "--dataset", str(small_set), "--scene", str(BOXES), "--input", "points"]
    line = _one_line_error(capsys, [*argv, "--out", str(blocker / "m.npz"), "--quiet"])
    assert "--out" in line and "is not a directory" in line
    line = _one_line_error(capsys, [*argv, "--out", str(tmp_path), "--quiet"])
    assert "is a directory" in line
    assert fitted == [] and blocker.read_text() == "keep"


def test_unwritable_json_and_plots_fail_before_evaluating(small_set, tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("keep")
    model = tmp_path / "m.npz"  # never read: the paths are checked first
    argv = ["evaluate", "--model", str(model), "--dataset", str(small_set)]
    line = _one_line_error(capsys, [*argv, "--json", str(blocker / "r.json")])
    assert line.startswith("error: --json") and "not a directory" in line
    line = _one_line_error(capsys, [*argv, "--plots", str(blocker)])
    assert line.startswith("error: --plots") and "not a directory" in line


@pytest.mark.skipif(
    not hasattr(__import__("os"), "geteuid") or __import__("os").geteuid() == 0,
    reason="root writes into read-only folders",
)
def test_read_only_folder_is_refused(tmp_path):
    from multiarm_sca.outputs import OutputPathError, check_output_file

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(OutputPathError, match="cannot write in"):
            check_output_file(ro / "r.json", "--json")
    finally:
        ro.chmod(0o700)


def test_read_only_file_system_is_refused(monkeypatch, tmp_path):
    """What a read-only mount does (EROFS on create), also for root."""
    import errno
    import tempfile

    from multiarm_sca.outputs import OutputPathError, check_output_dir

    def refuse(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "NamedTemporaryFile", refuse)
    with pytest.raises(OutputPathError, match=r"--plots .*cannot write in .*Read-only file system"):
        check_output_dir(tmp_path / "plots", "--plots")


def test_simulate_checks_its_outputs_first(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("keep")
    argv = ["simulate", "--no-sca", "--episodes", "1", "--scenario", "swap"]
    line = _one_line_error(capsys, [*argv, "--json", str(blocker / "m.json")])
    assert line.startswith("error: --json")
    line = _one_line_error(capsys, [*argv, "--export", str(blocker)])
    assert line.startswith("error: --export")


# ---------------------------------------------------------------- scenes
def _scene_with(tmp_path, old: str, new: str) -> Path:
    text = PANDA_TOML.read_text()
    assert old in text
    path = tmp_path / "scene.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("panda_finger_joint1 = 0.0,", "panda_finger_joint1 = nan,", "must be a finite number"),
        ("panda_finger_joint1 = 0.0,", "panda_finger_joint1 = inf,", "must be a finite number"),
        ("panda_finger_joint1 = 0.0,", "panda_finger_joint1 = true,", "must be a finite number"),
        ("inflation = 0.0", "inflation = nan", "geometry.inflation must be a finite number"),
        ("inflation = 0.0", "inflation = -0.01", "geometry.inflation must be a finite number"),
        (
            "panda_finger_joint1 = 0.0,",
            "panda_finger_joint1 = 0.5,",
            r"fixed value 0.5 of joint 'panda_finger_joint1' is outside its limits \[0, 0.04\]",
        ),
    ],
)
def test_bad_scene_values_are_refused(tmp_path, old, new, message):
    with pytest.raises(SceneError, match=message):
        load_scene(_scene_with(tmp_path, old, new))


def test_a_fixed_value_inside_the_limits_is_used(tmp_path):
    scene = load_scene(
        _scene_with(tmp_path, "panda_finger_joint1 = 0.0,", "panda_finger_joint1 = 0.03,")
    )
    assert scene.fixed_values["left/panda_finger_joint1"] == 0.03


# ---------------------------------------------------------------- model archives
def _deflate_bomb(path: Path, mf_arrays: dict[str, np.ndarray], inflated: int) -> None:
    """A valid model's members plus one member that inflates to ``inflated`` bytes of zeros
    (a few MB compressed per GB)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in mf_arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, arr, allow_pickle=False)
            zf.writestr(f"{name}.npy", buf.getvalue())
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            header, {"descr": "<f8", "fortran_order": False, "shape": (inflated // 8,)}
        )
        with zf.open("support_vectors_bomb.npy", "w", force_zip64=True) as fh:
            fh.write(header.getvalue())
            block = bytes(2**20)
            for _ in range(inflated // len(block)):
                fh.write(block)


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def test_a_deflate_bomb_is_refused_before_inflating(tmp_path, panda_pair, rng):
    import resource

    good = save_model(tmp_path / "m.npz", synthetic_model_file(panda_pair, rng, n_sv=10))
    bomb = tmp_path / "bomb.npz"
    _deflate_bomb(bomb, _arrays(good), inflated=600 << 20)  # 600 MiB of zeros
    assert bomb.stat().st_size < 5e6
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ModelFormatError, match=r"would inflate to 600.*refused before reading"):
        read_model_file(bomb)
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before
    assert grown_kib < 100 * 1024  # nothing near the 600 MiB was allocated


def test_a_header_declaring_a_huge_array_is_refused(tmp_path, panda_pair, rng):
    good = save_model(tmp_path / "m.npz", synthetic_model_file(panda_pair, rng, n_sv=10))
    arrays = _arrays(good)
    bad = tmp_path / "huge.npz"
    with zipfile.ZipFile(bad, "w") as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
            if name == "support_vectors":  # a header for 536 GiB, a few bytes of data
                np.lib.format.write_array_header_1_0(
                    buf, {"descr": "<f8", "fortran_order": False, "shape": (2**26, 1072)}
                )
                buf.write(arr.tobytes())
            else:
                np.lib.format.write_array(buf, arr, allow_pickle=False)
            zf.writestr(f"{name}.npy", buf.getvalue())
    with pytest.raises(ModelFormatError, match=r"'support_vectors' declares shape \(67108864"):
        read_model_file(bad)


def test_fortran_order_members_still_read(tmp_path, panda_pair, rng):
    good = save_model(tmp_path / "m.npz", synthetic_model_file(panda_pair, rng, n_sv=10))
    arrays = _arrays(good)
    path = tmp_path / "f.npz"
    with zipfile.ZipFile(path, "w") as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.array(arr, order="F"), allow_pickle=False)
            zf.writestr(f"{name}.npy", buf.getvalue())
    back = read_model_file(path)
    np.testing.assert_array_equal(back.support_vectors, arrays["support_vectors"])
