"""``multiarm-sca dataset``: resume after SIGKILL, Dask equals local, bad input."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from _dataset_helpers import BOXES, DATA, assert_same_dataset, tree_snapshot
from multiarm_sca.cli import main
from multiarm_sca.sampling import open_dataset


def _generate_args(out, *extra, scene="panda-pair", sampler="uniform", n="60000"):
    return [
        "dataset",
        "generate",
        "--scene",
        str(scene),
        "--sampler",
        sampler,
        "--n",
        n,
        "--out",
        str(out),
        "--seed",
        "11",
        "--chunk-size",
        "2000",
        "--features",
        "--workers",
        "1",
        "--quiet",
        *extra,
    ]


def _completed(out) -> list[int]:
    try:
        return json.loads((out / "zarr.json").read_text())["attributes"]["completed_chunks"]
    except (FileNotFoundError, KeyError, json.JSONDecodeError):
        return []


def test_resume_after_sigkill_gives_the_uninterrupted_data(tmp_path):
    out = tmp_path / "killed.zarr"
    cmd = [sys.executable, "-m", "multiarm_sca", *_generate_args(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while len(_completed(out)) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = _completed(out)
    assert 3 <= len(done) < 30  # killed mid-way
    with pytest.raises(Exception, match="incomplete"):
        open_dataset(out)
    assert main([*_generate_args(out), "--resume"]) == 0
    ref = tmp_path / "ref.zarr"
    assert main(_generate_args(ref)) == 0
    assert_same_dataset(out, ref)
    assert open_dataset(out).attrs["generation_seconds"] > 0


def test_dask_cluster_equals_local(tmp_path):
    from distributed import LocalCluster

    args = {"scene": BOXES, "sampler": "boundary", "n": "3000"}
    local = tmp_path / "local.zarr"
    assert main(_generate_args(local, **args)) == 0
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        dask = tmp_path / "dask.zarr"
        rc = main([*_generate_args(dask, **args), "--scheduler", cluster.scheduler_address])
        assert rc == 0
    assert_same_dataset(local, dask)


def test_info(tmp_path, capsys):
    out = tmp_path / "d.zarr"
    assert main(_generate_args(out, scene=BOXES, sampler="balanced", n="1000")) == 0
    capsys.readouterr()
    assert main(["dataset", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rows        1000" in text and "collided 500 (0.5000)" in text
    assert "scene       two-boxes" in text and "seed 11" in text and "balanced" in text


def _run_error(capsys, argv, expected: int = 1) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == expected, err  # 2: usage error, 1: the work failed
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def _bad_scene_files(tmp_path):
    missing_urdf = tmp_path / "missing_urdf.toml"
    missing_urdf.write_text(BOXES.read_text().replace("two_boxes.urdf", "nowhere.urdf"))
    urdf = (DATA / "two_boxes.urdf").read_text()
    (tmp_path / "mesh.urdf").write_text(
        urdf.replace('<sphere radius="0.1"/>', '<mesh filename="missing.stl"/>')
    )
    missing_mesh = tmp_path / "missing_mesh.toml"
    missing_mesh.write_text(BOXES.read_text().replace("two_boxes.urdf", "mesh.urdf"))
    invalid = tmp_path / "invalid.toml"
    invalid.write_text("name = 'x'\n[[robots]\nurdf = ")
    return missing_urdf, missing_mesh, invalid


def test_bad_input_one_line_errors(tmp_path, capsys):
    missing_urdf, missing_mesh, invalid = _bad_scene_files(tmp_path)
    out = tmp_path / "x.zarr"
    cases = [
        ({"scene": "panda-quartet"}, "unknown scene 'panda-quartet'"),
        ({"scene": missing_urdf}, "nowhere.urdf"),
        ({"scene": missing_mesh}, "missing.stl"),
        ({"scene": invalid}, "invalid TOML"),
    ]
    for kw, msg in cases:
        line = _run_error(capsys, _generate_args(out, **kw), 2 if msg.startswith("--") else 1)
        assert msg in line, line
        assert not out.exists()
    for n in ("0", "-5"):  # usage errors (argparse)
        assert main(_generate_args(out, n=n)) == 2
        assert f"argument --n: must be an integer >= 1, got '{n}'" in capsys.readouterr().err
        assert not out.exists()
    line = _run_error(capsys, _generate_args(out, "--pair", "a,z", scene=BOXES))
    assert "no arm 'z'" in line
    line = _run_error(capsys, ["dataset", "info", str(tmp_path / "none.zarr")])
    assert "does not exist" in line


def test_existing_output_and_foreign_resume_are_refused(tmp_path, capsys):
    out = tmp_path / "d.zarr"
    assert main(_generate_args(out, scene=BOXES, n="500")) == 0
    capsys.readouterr()
    before = tree_snapshot(out)
    line = _run_error(capsys, _generate_args(out, scene=BOXES, n="500"))
    assert "already exists" in line
    line = _run_error(capsys, [*_generate_args(out, n="500"), "--resume"])
    assert "made with scene 'two-boxes'" in line
    line = _run_error(
        capsys, [*_generate_args(out, scene=BOXES, sampler="balanced", n="500"), "--resume"]
    )
    assert "sampler uniform, not balanced" in line
    assert tree_snapshot(out) == before
    other = tmp_path / "file.txt"
    other.write_text("keep me")
    line = _run_error(capsys, _generate_args(other, scene=BOXES, n="5"), expected=2)
    assert "exists and is not a directory" in line and other.read_text() == "keep me"
    assert np.array_equal(open_dataset(out).label.shape, (500,))
