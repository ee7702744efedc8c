"""Reliability of the command line, the file writers, the samplers and the episode files: each
bad input or failure gets one line (usage errors exit 2, failed work 1), nothing half-written
is left, and no sampler or server waits forever (docs/reliability.md, "Command line, files,
samplers and episodes")."""

from __future__ import annotations

import errno
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from _dataset_helpers import BOXES, DATA
from _episode_helpers import synthetic_record
from multiarm_sca import files
from multiarm_sca.cli import main
from multiarm_sca.sampling import SamplingError
from multiarm_sca.sampling.balanced import BalancedSampler
from multiarm_sca.sampling.boundary import BoundarySampler
from multiarm_sca.sampling.near_surface import NearSurfaceSampler
from multiarm_sca.sampling.sampler import draw_budget
from multiarm_sca.sim.episode import EpisodeFileError, read_episode_file, write_episode_file

ROOT = Path(__file__).resolve().parents[1]
GEN = ["dataset", "generate", "--scene", str(BOXES), "--workers", "1", "--quiet"]


def one_line(err: str) -> str:
    """The stderr of a failed command: exactly one line, no traceback."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def usage_line(err: str) -> str:
    """An argparse usage error prints the usage first, then one 'error:' line."""
    assert "Traceback" not in err, err
    return [ln for ln in err.splitlines() if "error:" in ln][-1]


# --- 1. nothing waits forever -------------------------------------------------------------


class _Labeller:
    """Labels every configuration collided (or none), counting the draws."""

    def __init__(self, collided: bool):
        self.value, self.draws = collided, 0

    def collided(self, Q, check=False):
        self.draws += len(Q)
        return np.full(len(Q), self.value)


FAKE_SCENE = SimpleNamespace(
    name="fake", n_active=2, lower=np.zeros(2), upper=np.ones(2), n_features=2
)


@pytest.mark.parametrize("collided", [False, True])
@pytest.mark.parametrize(
    "sampler", [BalancedSampler(), BoundarySampler(), NearSurfaceSampler()], ids=lambda s: s.name
)
def test_a_sampler_gives_up_within_its_budget_when_a_class_never_occurs(sampler, collided):
    lab = _Labeller(collided)
    with pytest.raises(SamplingError) as info:
        sampler.sample_chunk(FAKE_SCENE, lab, np.random.default_rng(0), 1000)
    # given up after a few batches, far inside the budget (the draws, not the time, counted)
    assert lab.draws <= draw_budget(1000) // 50
    why = "unable to touch" if not collided else "always be in contact"
    assert why in str(info.value) and "\n" not in str(info.value)


def test_a_sampler_still_finds_a_rare_class():
    """1 in 2000 collided: the budget does not stop a chunk that can finish."""

    class Rare(_Labeller):
        def collided(self, Q, check=False):
            self.draws += len(Q)
            return Q[:, 0] < 0.0005

    out = BalancedSampler().sample_chunk(FAKE_SCENE, Rare(False), np.random.default_rng(1), 100)
    assert (out.label == -1).sum() == 50


def test_generate_with_a_scene_that_cannot_collide_ends_in_one_line(tmp_path, monkeypatch, capsys):
    from multiarm_sca.sampling.labeller import CollisionLabeller

    monkeypatch.setattr(
        CollisionLabeller, "collided", lambda self, Q, check=True: np.zeros(len(Q), bool)
    )
    out = tmp_path / "b.zarr"
    assert main([*GEN, "--sampler", "balanced", "--n", "200", "--out", str(out)]) == 1
    assert "unable to touch" in one_line(capsys.readouterr().err)
    assert not out.exists()


def test_workers_are_capped_at_the_chunks(tmp_path, monkeypatch, capsys):
    import joblib

    def no_pool(*args, **kwargs):
        raise AssertionError("one chunk needs no worker processes")

    monkeypatch.setattr(joblib, "Parallel", no_pool)
    argv = ["dataset", "generate", "--scene", str(BOXES), "--n", "100", "--workers", "1000"]
    assert main([*argv, "-v", "--out", str(tmp_path / "w.zarr")]) == 0
    err = capsys.readouterr().err
    assert "1000 worker processes asked for 1 chunk(s) to make: using 1" in err


@pytest.mark.parametrize("host", ["nonexistent.invalid", "256.1.1.1"])
def test_view_on_an_address_that_does_not_exist_is_a_usage_error(host, capsys):
    pytest.importorskip("viser")
    assert main(["view", "panda-pair", "--host", host]) == 2  # (before serving: no hang)
    assert f"--host {host}" in one_line(capsys.readouterr().err)


# --- 2. full disk -------------------------------------------------------------------------


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _no_space(monkeypatch) -> None:
    """Every write of multiarm_sca.files fails as on a full disk (at the sync)."""
    monkeypatch.setattr(files.os, "fsync", _enospc)


def _tiny_disk(monkeypatch, free: int = 4096) -> None:
    real = os.statvfs(".")
    fake = SimpleNamespace(f_bavail=free // real.f_frsize, f_frsize=real.f_frsize)
    monkeypatch.setattr(files.os, "statvfs", lambda path: fake)


def test_atomic_write_leaves_nothing_of_a_failed_write(tmp_path, monkeypatch):
    target = tmp_path / "f.json"
    target.write_text("old")
    _no_space(monkeypatch)
    with pytest.raises(files.FileWriteError, match="no space left on device"):
        files.write_text(target, "new")
    assert target.read_text() == "old" and sorted(tmp_path.iterdir()) == [target]
    with pytest.raises(files.FileWriteError):
        files.write_text(tmp_path / "new.json", "x")
    assert sorted(tmp_path.iterdir()) == [target]


def test_the_free_space_is_checked_before_writing(tmp_path, monkeypatch):
    _tiny_disk(monkeypatch)
    with pytest.raises(files.FileWriteError, match=r"needs about .* MB free"):
        files.write_bytes(tmp_path / "big.bin", b"x" * 10_000)
    assert not (tmp_path / "big.bin").exists()


def test_scene_init_on_a_full_disk_leaves_no_empty_toml(tmp_path, monkeypatch, capsys):
    out = tmp_path / "s.toml"
    panda = "erd:panda_description/urdf/panda.urdf"
    argv = ["scene", "init", panda, panda, "--out", str(out)]
    with monkeypatch.context() as m:
        _no_space(m)
        assert main(argv) == 1
        line = one_line(capsys.readouterr().err)
    assert f"cannot write {out}: no space left on device" in line
    assert list(tmp_path.iterdir()) == []
    assert main(argv) == 0 and out.stat().st_size > 0  # the rerun is not blocked


def test_write_json_on_a_full_disk_is_one_error(tmp_path, monkeypatch):
    from multiarm_sca.commands.common import write_json

    _no_space(monkeypatch)
    with pytest.raises(files.FileWriteError, match="no space left"):
        write_json(tmp_path / "r.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_episode_export_on_a_full_disk_leaves_no_file(tmp_path, monkeypatch, panda_pair):
    from multiarm_sca.sim.runner import export_records

    _no_space(monkeypatch)
    with pytest.raises(files.FileWriteError, match="no space left"):
        export_records([synthetic_record(panda_pair)], tmp_path / "e", csv=True)
    assert list((tmp_path / "e").iterdir()) == []


def test_save_model_on_a_full_disk_leaves_the_old_file(tmp_path, monkeypatch, panda_pair, rng):
    from _runtime_helpers import synthetic_model_file
    from multiarm_sca.runtime import save_model

    path = save_model(tmp_path / "m.npz", synthetic_model_file(panda_pair, rng))
    before = path.read_bytes()
    _no_space(monkeypatch)
    with pytest.raises(files.FileWriteError, match="no space left"):
        save_model(path, synthetic_model_file(panda_pair, rng))
    assert path.read_bytes() == before and sorted(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize("kind", ["gamma", "clearance"])
def test_train_checks_the_space_before_the_fit(tmp_path, monkeypatch, capsys, kind):
    import multiarm_sca.learning.workflow as workflow

    monkeypatch.setattr(workflow, "train_pair_model", _enospc)  # must not be reached
    _tiny_disk(monkeypatch)
    out = tmp_path / "m.npz"
    argv = ["train", "--kind", kind, "--dataset", str(tmp_path / "d"), "--out", str(out)]
    assert main(argv) == 1
    assert "the model needs about" in one_line(capsys.readouterr().err)
    assert not out.exists()


# --- 3. one line instead of a traceback ---------------------------------------------------


@pytest.fixture(scope="module")
def episode(tmp_path_factory, panda_pair):
    path = tmp_path_factory.mktemp("ep") / "swap-0-sca.npz"
    return write_episode_file(path, synthetic_record(panda_pair))


def _rewrite(src: Path, dst: Path, **changes) -> Path:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    for k in [k for k, v in changes.items() if v is None]:
        del arrays[k]
    np.savez(dst, **arrays)
    return dst


def test_bad_episode_files_are_one_line(tmp_path, episode, panda_pair):
    data = episode.read_bytes()
    cases = {
        "truncated": (data[: len(data) // 2], "not a"),
        "empty": (b"", r"not an episode file \(npz\)"),
        "text": (b"hello", r"not an episode file \(npz\)"),
    }
    for name, (content, match) in cases.items():
        p = tmp_path / f"{name}.npz"
        p.write_bytes(content)
        with pytest.raises(EpisodeFileError, match=match):
            read_episode_file(p, panda_pair)
    bad = _rewrite(episode, tmp_path / "g.npz", gamma=np.zeros(7))
    with pytest.raises(EpisodeFileError, match="gamma"):
        read_episode_file(bad, panda_pair)


def test_a_short_t_names_the_real_mismatch(tmp_path, episode, panda_pair):
    bad = _rewrite(episode, tmp_path / "t.npz", t=np.arange(1, 5) * 0.002)
    with pytest.raises(EpisodeFileError, match=r"t has 4 steps, so q needs 5 rows \(q \(13, 14\)"):
        read_episode_file(bad, panda_pair)


def test_a_toml_that_is_not_utf8_is_one_line(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_bytes(b'name = "x\xff"\n')
    assert main(["scene", "show", str(p)]) == 1
    assert "is not UTF-8 text (byte 0xff at offset 9)" in one_line(capsys.readouterr().err)


def test_unwritable_outputs_are_usage_errors(tmp_path, capsys):
    argv = ["scene", "init", str(DATA / "two_boxes.urdf"), "--out", "/proc/zz.toml"]
    assert main(argv) == 2
    assert "--out /proc/zz.toml" in one_line(capsys.readouterr().err)
    if pytest.importorskip("viser"):
        assert main(["view", "panda-pair", "--screenshot", "/proc/x.png"]) == 2
        assert "--screenshot /proc/x.png" in one_line(capsys.readouterr().err)


def test_a_closed_pipe_ends_quietly():
    # the reader has gone before anything is written (as `| head` once it has its lines)
    cmd = f"{sys.executable} -m multiarm_sca scene show panda-pair | true"
    out = subprocess.run(
        ["bash", "-c", cmd + "; exit ${PIPESTATUS[0]}"], capture_output=True, text=True,
        timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT / "src")},
    )  # fmt: skip
    assert out.stderr == "" and out.returncode == 141


# --- 4. datasets checked against their own metadata ---------------------------------------


@pytest.fixture
def small(tmp_path):
    out = tmp_path / "d.zarr"
    assert main([*GEN, "--n", "3000", "--chunk-size", "1000", "--out", str(out)]) == 0
    return out


def _set_attrs(path: Path, **attrs) -> None:
    meta = json.loads((path / "zarr.json").read_text())
    meta["attributes"].update(attrs)
    (path / "zarr.json").write_text(json.dumps(meta))


def test_verify_reports_chunks_without_checksums(small, capsys):
    _set_attrs(small, chunk_checksums={})
    capsys.readouterr()
    assert main(["dataset", "verify", str(small)]) == 1
    cap = capsys.readouterr()
    assert cap.out.count("is unchecked (no checksum recorded)") == 6  # q and label, 3 chunks
    assert "3 of 3 chunk(s)" in one_line(cap.err)


@pytest.mark.parametrize(
    ("attrs", "match"),
    [
        ({"completed_chunks": list(range(20)), "complete": False}, r"chunk\(s\) \[3, 4, 5"),
        ({"chunk_checksums": None}, "chunk_checksums must be a table"),
        ({"n_chunks": 12}, "n_chunks 12 does not fit"),
    ],
)
def test_corrupted_progress_metadata_is_refused(small, capsys, attrs, match):
    import re

    _set_attrs(small, **attrs)
    for argv in (["dataset", "verify", str(small)], ["dataset", "info", str(small)]):
        assert main(argv) == 1
        assert re.search(match, one_line(capsys.readouterr().err))


def test_a_label_other_than_plus_or_minus_one_is_refused(small, tmp_path, capsys):
    import zarr

    from multiarm_sca.sampling.integrity import block_checksum

    g = zarr.open_group(str(small), mode="r+")
    label = g["label"][0:1000]
    label[5] = 2
    g["label"][0:1000] = label
    sums = dict(g.attrs["chunk_checksums"])
    sums["0"] = {**sums["0"], "label": block_checksum(label)}  # consistent, but invalid
    g.attrs["chunk_checksums"] = sums
    assert main(["dataset", "verify", str(small)]) == 1
    assert "labels other than -1 and +1: 2" in capsys.readouterr().out
    out = tmp_path / "m.npz"
    assert main(["train", "--dataset", str(small), "--out", str(out), "--budget", "10"]) == 1
    assert "labels other than -1 and +1" in one_line(capsys.readouterr().err)
    assert not out.exists()


# --- 5. leftovers and messages ------------------------------------------------------------


def test_an_empty_incomplete_dataset_is_replaced(tmp_path, capsys):
    from multiarm_sca.sampling import make_sampler
    from multiarm_sca.sampling.generate import dataset_attributes
    from multiarm_sca.sampling.store import DatasetWriter
    from multiarm_sca.scene import load_scene

    out = tmp_path / "e.zarr"
    attrs = dataset_attributes(
        load_scene(BOXES), make_sampler("uniform"), 100, seed=0, chunk_size=1000,
        features=False, arm_pair=None,
    )  # fmt: skip
    DatasetWriter.create(out, attrs).close()  # as a run killed before its first chunk
    assert main([*GEN, "--n", "100", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "replacing the incomplete dataset left there with no finished chunk" in err


def test_sigterm_before_the_first_chunk_leaves_no_directory(tmp_path):
    out = tmp_path / "t.zarr"
    code = (
        "import numpy as np, sys\n"
        "from multiarm_sca.sampling.labeller import CollisionLabeller\n"
        "import time\n"
        "def slow(self, Q, check=True):\n"
        "    time.sleep(60)\n"
        "CollisionLabeller.collided = slow\n"
        "from multiarm_sca.cli import main\n"
        f"sys.exit(main({[*GEN, '--n', '100', '--out', str(out)]!r}))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not (out / "zarr.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 143
    assert not out.exists()


def test_view_refuses_an_episode_of_another_scene(episode):
    from multiarm_sca.scene import load_scene

    with pytest.raises(EpisodeFileError, match=r"recorded on scene 'panda-pair'.*not on 'baxter'"):
        read_episode_file(episode, load_scene("baxter"))


def test_an_episode_without_a_scene_warns_once_and_is_checked_by_shape(
    tmp_path, episode, panda_pair, caplog
):
    old = _rewrite(episode, tmp_path / "old.npz", scene_name=None, scene_fingerprint=None)
    with caplog.at_level(logging.WARNING, logger="multiarm_sca"):
        read_episode_file(old, panda_pair)
        read_episode_file(old, panda_pair)
    assert caplog.text.count("records no scene") == 1
    from multiarm_sca.scene import load_scene

    with pytest.raises(EpisodeFileError, match=r"q has shape \(13, 14\), scene 'panda-trio' needs"):
        read_episode_file(old, load_scene("panda-trio"))


def test_episodes_with_impossible_values_are_refused(tmp_path, episode, panda_pair):
    with np.load(episode) as z:
        q = z["q"].copy()
    nan_q, far_q = q.copy(), q.copy()
    nan_q[3, 2] = np.nan
    far_q[4, 0] = panda_pair.upper[0] + 10
    for change, match in [
        ({"q": nan_q}, r"'q' is not finite at index \(3, 2\)"),
        ({"q": far_q}, "q\\[4\\] of joint .* 10 past its limits"),
        ({"dt": np.array(0.0)}, "dt must be one finite number > 0"),
    ]:
        bad = _rewrite(episode, tmp_path / "bad.npz", **change)
        with pytest.raises(EpisodeFileError, match=match):
            read_episode_file(bad, panda_pair)


def test_a_clearance_dataset_from_a_gone_scene_file_asks_for_scene():
    from multiarm_sca.commands.train import _dataset_scene
    from multiarm_sca.scene import SceneError

    attrs = {"scene": "ur5-pair", "scene_record": {"source": "/gone/ur5-pair.toml"}}
    with pytest.raises(
        SceneError, match=r"made from the scene file /gone/ur5-pair\.toml .*--scene PATH"
    ):
        _dataset_scene("d.zarr", attrs)
    attrs["scene_record"]["source"] = str(BOXES)
    assert _dataset_scene("d.zarr", attrs) == str(BOXES)


def test_simulate_with_a_clearance_model_says_so_in_cli_terms(tmp_path, capsys):
    p = tmp_path / "cl.npz"
    np.savez(p, kind=np.array("clearance"))
    assert main(["simulate", "--model", str(p), "--episodes", "1"]) == 1
    line = one_line(capsys.readouterr().err)
    assert "is a clearance model: simulate takes Γ model files" in line
    assert "load_model" not in line


def test_a_nan_urdf_limit_is_one_line(tmp_path, capfd):
    urdf = (DATA / "two_boxes.urdf").read_text().replace('lower="0"', 'lower="nan"', 1)
    (tmp_path / "two_boxes.urdf").write_text(urdf)
    for f in DATA.glob("*.stl"):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    scene = tmp_path / "s.toml"
    scene.write_text(BOXES.read_text())
    capfd.readouterr()
    assert main(["scene", "show", str(scene)]) == 1
    assert "lower value (nan) is not a valid float" in one_line(capfd.readouterr().err)


# --- 6. every invalid value is a usage error (exit 2) -------------------------------------

USAGE = [
    (["simulate", "--scenario", "bogus"], "--scenario"),
    (["simulate", "--margin", "0.1"], "must exceed --margin"),
    (["simulate", "--activation", "0.012"], "--activation 0.012"),
    (["simulate", "--dt", "1"], "--dt 1"),
    (["simulate", "--keep", "bogus"], "--keep"),
    (["dataset", "generate", "--n", "9", "--out", "x", "--ratio", "2"], "--ratio"),
    (["dataset", "generate", "--n", "9", "--out", "x", "--tol", "0"], "--tol"),
    (["dataset", "generate", "--n", "9", "--out", "x", "--sigma", "-1"], "--sigma"),
    (["dataset", "generate", "--n", "9", "--out", "x", "--per-point", "0"], "--per-point"),
    (["dataset", "generate", "--n", "9", "--out", "x", "--clearance-cap", "0"], "--clearance-cap"),
    (
        ["dataset", "generate", "--n", "9", "--out", "x", "--clearance-cap", "inf"],
        "--clearance-cap",
    ),
    (["dataset", "generate", "--n", "9", "--out", "x", "--seed", str(2**64)], "--seed"),
    (["train", "--dataset", "d", "--out", "m.npz", "--max-points", "10"], "--max-points"),
    (["train", "--dataset", "d", "--out", "m.npz", "--preset", "quick"], "--preset and --margin"),
    (["train", "--dataset", "d", "--out", "m.npz", "--margin", "0.01"], "--preset and --margin"),
    (
        ["train", "--kind", "clearance", "--pair", "left,left", "--dataset", "d", "--out", "m"],
        "--pair",
    ),
]


@pytest.mark.parametrize(
    ("argv", "named"), USAGE, ids=lambda v: " ".join(v) if isinstance(v, list) else None
)
def test_invalid_values_are_usage_errors(argv, named, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert named in usage_line(capsys.readouterr().err)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["view", "panda-pair", "--q", "1,2,3"], "--q has 3 values, scene 'panda-pair' needs 14"),
        (["view", "panda-pair", "--obstacle", "{bad"], "--obstacle"),
        (["view", "panda-pair", "--port", "70000"], "--port"),
    ],
)
def test_invalid_view_values_are_usage_errors(argv, named, capsys):
    pytest.importorskip("viser")
    assert main(argv) == 2
    assert named in usage_line(capsys.readouterr().err)


def test_a_clearance_margin_above_the_cap_is_a_usage_error(tmp_path, capsys):
    d = tmp_path / "c.zarr"
    argv = [*GEN, "--n", "200", "--clearance", "--clearance-cap", "0.2", "--out", str(d)]
    assert main(argv) == 0
    argv = ["train", "--kind", "clearance", "--dataset", str(d), "--out", str(tmp_path / "m")]
    assert main([*argv, "--margin", "5"]) == 2
    assert "below the dataset's clearance cap 0.2 m" in one_line(capsys.readouterr().err)
