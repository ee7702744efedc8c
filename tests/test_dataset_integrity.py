"""Datasets that detect their own corruption: per-chunk checksums checked on every read,
``dataset verify``, ``--resume`` remaking bad chunks; one writer at a time; sizes, seeds and a
full disk refused before or without leaving anything behind."""

from __future__ import annotations

import errno
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _dataset_helpers import BOXES, assert_same_dataset
from multiarm_sca.cli import main
from multiarm_sca.learning.data import load_pair_data
from multiarm_sca.sampling import DatasetError, SamplingError, generate_dataset, make_sampler
from multiarm_sca.sampling.store import open_dataset
from multiarm_sca.scene import load_scene

ARGS = ["--scene", str(BOXES), "--sampler", "uniform", "--seed", "3", "--chunk-size", "100"]


def _generate(out: Path, *extra: str, n: str = "500") -> int:
    argv = ["dataset", "generate", *ARGS, "--n", n, "--out", str(out), "--workers", "1"]
    return main([*argv, "--features", "--quiet", *extra])


@pytest.fixture
def fresh(tmp_path) -> tuple[Path, Path]:
    """A dataset to damage and an untouched copy made with the same arguments."""
    out, ref = tmp_path / "d.zarr", tmp_path / "ref.zarr"
    assert _generate(out) == 0 and _generate(ref) == 0
    return out, ref


def _chunk_file(out: Path, array: str, k: int) -> Path:
    return out / array / "c" / str(k) if array == "label" else out / array / "c" / str(k) / "0"


def _flip_byte(path: Path, at: int | None = None) -> None:
    data = bytearray(path.read_bytes())
    i = len(data) // 2 if at is None else at
    data[i] ^= 0xFF
    path.write_bytes(bytes(data))


DAMAGE = {
    "deleted label": ("label", lambda p: p.unlink(), "missing"),
    "deleted q": ("q", lambda p: p.unlink(), "missing"),
    "deleted features": ("features", lambda p: p.unlink(), "missing"),
    "flipped byte in q": ("q", _flip_byte, "(damaged|unreadable)"),
    "flipped byte in label": ("label", _flip_byte, "(damaged|unreadable)"),
    "truncated q": ("q", lambda p: p.write_bytes(p.read_bytes()[:7]), "unreadable"),
}


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_damaged_chunk_is_reported_refused_and_remade(fresh, capsys, case):
    out, ref = fresh
    array, damage, kind = DAMAGE[case]
    damage(_chunk_file(out, array, 2))
    capsys.readouterr()

    # info no longer says complete, and names the chunk
    assert main(["dataset", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "status      DAMAGED" in text and "complete (" not in text
    assert f"chunk 2 of '{array}' (rows 200–299)" in text

    # verify lists it and fails with one line
    assert main(["dataset", "verify", str(out)]) == 1  # a failure of the work
    cap = capsys.readouterr()
    assert f"chunk 2 of '{array}'" in cap.out
    assert re.search(kind, cap.out), cap.out
    assert cap.err.count("\n") == 1 and "1 of 5 chunk(s) missing or damaged" in cap.err

    # every reader refuses it
    ds = open_dataset(out)
    with pytest.raises(DatasetError, match=f"chunk 2 of '{array}'.*--resume"):
        getattr(ds, array)
    with pytest.raises(DatasetError, match=f"chunk 2 of '{array}'"):
        load_pair_data(out, load_scene(BOXES))

    # --resume remakes exactly the data of an undamaged run
    assert _generate(out, "--resume") == 0
    assert "remaking 1 missing or damaged chunk(s): 2" in capsys.readouterr().err  # a warning
    assert_same_dataset(out, ref)
    assert open_dataset(out).verify() == []


def test_evaluate_and_train_refuse_a_dataset_with_a_deleted_chunk(fresh, tmp_path, capsys):
    out, ref = fresh
    argv = ["train", "--scene", str(BOXES), "--input", "points", "--budget", "20", "--quiet"]
    model = tmp_path / "m.npz"
    assert main([*argv, "--dataset", str(ref), "--out", str(model), "--no-calibration"]) == 0
    _chunk_file(out, "label", 1).unlink()
    capsys.readouterr()
    rc = main([*argv, "--dataset", str(out), "--out", str(tmp_path / "m2.npz")])
    err = capsys.readouterr().err
    assert rc == 1 and "chunk 1 of 'label' (rows 100–199) is missing" in err
    assert not (tmp_path / "m2.npz").exists()
    rc = main(["evaluate", "--model", str(model), "--dataset", str(out), "--scene", str(BOXES)])
    cap = capsys.readouterr()
    assert rc == 1 and "chunk 1 of 'label' (rows 100–199) is missing" in cap.err
    assert "missed_collision" not in cap.out  # no table of wrong metrics


def test_verify_of_an_intact_dataset(fresh, capsys):
    out, _ = fresh
    capsys.readouterr()
    assert main(["dataset", "verify", str(out)]) == 0
    assert "5 chunk(s) intact (complete)" in capsys.readouterr().out
    sums = json.loads((out / "zarr.json").read_text())["attributes"]["chunk_checksums"]
    assert sorted(sums, key=int) == ["0", "1", "2", "3", "4"]
    assert set(sums["0"]) == {"q", "label", "features"}


def test_an_extra_row_chunked_array_is_checked_too(fresh):
    """An array added to the group later (e.g. by a newer version) is covered by verify."""
    import zarr

    out, _ = fresh
    g = zarr.open_group(str(out), mode="r+")
    extra = g.create_array("extra", shape=(500,), chunks=(100,), dtype="float32", fill_value=0)
    extra[:] = 1.0
    assert open_dataset(out).verify() == []  # no checksums: present and readable is intact
    (out / "extra" / "c" / "3").unlink()
    problems = open_dataset(out).verify()
    assert [p.kind for p in problems if p.chunk == 3] == ["missing"]


def test_two_generate_processes_on_one_output_one_fails(tmp_path):
    out = tmp_path / "race.zarr"

    def argv(seed: int) -> list[str]:
        cmd = [sys.executable, "-m", "multiarm_sca", "dataset", "generate", "--scene", str(BOXES)]
        cmd += ["--n", "2000", "--chunk-size", "100", "--seed", str(seed), "--out", str(out)]
        return [*cmd, "--workers", "1", "--quiet"]

    procs = [subprocess.Popen(argv(s), stderr=subprocess.PIPE) for s in (1, 2)]
    results = [(p.wait(timeout=120), p.stderr.read().decode()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 1], results
    err = next(e for rc, e in results if rc == 1)
    assert "already exists" in err or "being written by another process" in err
    ds = open_dataset(out)
    seed = ds.attrs["seed"]
    ref = tmp_path / "ref.zarr"
    generate_dataset(
        load_scene(BOXES), make_sampler("uniform"), 2000, ref, seed=seed, chunk_size=100,
        workers=1, progress=False,
    )  # fmt: skip
    assert_same_dataset(out, ref)


def test_a_second_writer_is_locked_out(fresh):
    from multiarm_sca.sampling.store import DatasetWriter

    out, _ = fresh
    attrs = dict(open_dataset(out).attrs)
    with DatasetWriter.resume(out, attrs):
        with pytest.raises(DatasetError, match="being written by another process"):
            DatasetWriter.resume(out, attrs)
    DatasetWriter.resume(out, attrs).close()  # released


@pytest.mark.parametrize(
    ("n", "seed", "message"),
    [
        (10**18, 0, "chunks \\(at most 100000\\)"),
        (10**9, 0, "GB uncompressed"),
        (100, -1, "seed must be an integer in \\[0, 2\\*\\*63\\)"),
    ],
)
def test_impossible_sizes_and_seeds_leave_nothing(tmp_path, monkeypatch, n, seed, message):
    import shutil

    import multiarm_sca.sampling.generate as gen

    out = tmp_path / "big.zarr"
    scene = load_scene(BOXES)
    usage = shutil.disk_usage(tmp_path)
    # 1e9 rows of 9 bytes: refused on a disk with 1 GB free
    monkeypatch.setattr(gen.shutil, "disk_usage", lambda p: usage._replace(free=10**9))
    with pytest.raises(SamplingError, match=message):
        generate_dataset(
            scene, make_sampler("uniform"), n, out, seed=seed, chunk_size=50_000, workers=1,
            progress=False, features=False,
        )  # fmt: skip
    assert not out.exists()


def test_cli_huge_n_and_negative_seed(tmp_path, capsys):
    out = tmp_path / "x.zarr"
    assert _generate(out, n="1e18") == 1
    assert "chunks (at most 100000)" in capsys.readouterr().err
    assert not out.exists()
    assert _generate(out, "--seed", "-1") == 2
    assert "argument --seed: must be an integer in [0, 2**63), got '-1'" in capsys.readouterr().err
    assert not out.exists()


def test_full_disk_is_one_line_and_resumable(tmp_path, capsys, monkeypatch):
    """ENOSPC while a chunk is written: one-line error, the finished chunks kept, --resume
    finishes the same data."""
    import zarr.storage._local as local

    out, ref = tmp_path / "full.zarr", tmp_path / "ref.zarr"
    assert _generate(ref) == 0
    real_put = local._put

    def put(path, value, exclusive=False):
        if "c" in path.parts and path.parts[path.parts.index("c") + 1] == "3":  # chunk 3
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_put(path, value, exclusive)

    monkeypatch.setattr(local, "_put", put)
    capsys.readouterr()
    assert _generate(out) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write chunk 3 (no space left on device)" in err
    assert "Traceback" not in err and "--resume" in err
    done = json.loads((out / "zarr.json").read_text())["attributes"]["completed_chunks"]
    assert done == [0, 1, 2]
    monkeypatch.setattr(local, "_put", real_put)
    assert _generate(out, "--resume") == 0
    assert_same_dataset(out, ref)


def test_a_failure_before_any_chunk_leaves_no_directory(tmp_path, monkeypatch):
    import multiarm_sca.sampling.generate as gen

    def boom(*args, **kwargs):
        raise SamplingError("labeller failed")

    monkeypatch.setattr(gen, "make_chunk", boom)
    out = tmp_path / "none.zarr"
    with pytest.raises(SamplingError, match="labeller failed"):
        generate_dataset(
            load_scene(BOXES), make_sampler("uniform"), 300, out, chunk_size=100, workers=1,
            progress=False,
        )  # fmt: skip
    assert not out.exists()


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_kill_9_of_generate_leaves_no_worker_running(tmp_path):
    out = tmp_path / "k.zarr"
    argv = [sys.executable, "-m", "multiarm_sca", "dataset", "generate", "--sampler", "uniform"]
    argv += ["--n", "400000", "--chunk-size", "2000", "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen([*argv, "--quiet"], stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while time.monotonic() < deadline and len(workers) < 2:
        workers = _children(proc.pid)  # loky's workers (and its resource tracker)
        done = (out / "zarr.json").exists() and json.loads((out / "zarr.json").read_text())[
            "attributes"
        ]["completed_chunks"]
        if done and len(workers) >= 2:
            break
        time.sleep(0.05)
    assert len(workers) >= 2, "the run did not start its workers"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert left == []
