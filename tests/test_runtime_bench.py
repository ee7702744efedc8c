"""``multiarm-sca bench``: runs on a model file and prints the breakdown and the peers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from _runtime_helpers import synthetic_model_file
from multiarm_sca.bench import stats_us
from multiarm_sca.cli import main
from multiarm_sca.runtime import save_model


def test_stats_are_in_microseconds():
    s = stats_us(np.r_[np.full(99, 1e-6), 1e-3])
    assert s["median"] == 1.0 and s["max"] == 1000.0 and s["n"] == 100
    assert 1.0 <= s["p99"] <= 1000.0


def test_bench_command_prints_the_tables(tmp_path, panda_pair, capsys):
    path = save_model(tmp_path / "m.npz", synthetic_model_file(panda_pair, np.random.default_rng(0),
                                                              n_sv=60))  # fmt: skip
    out_json = tmp_path / "bench.json"
    rc = main(["bench", "--model", str(path), "--steps", "200", "--peer-repeats", "3",
               "--json", str(out_json)])  # fmt: skip
    assert rc == 0
    cap = capsys.readouterr()
    out = cap.out
    # progress on stderr: one control-loop block, one Γ + ∇Γ block, the peers
    assert "bench" in cap.err and "3/3" in cap.err and "peers" in cap.err
    assert "block/s" not in out and "\r" not in out
    assert "| 60 | " in out and "solved 200" in out
    for peer in ("coal distance", "meshes", "convex hulls", "SVC.decision_function",
                 "pink SelfCollisionBarrier", "mink CollisionAvoidanceLimit"):  # fmt: skip
        assert peer in out
    assert out_json.exists()
    quiet_json = tmp_path / "quiet.json"
    rc = main(["-q", "bench", "--model", str(path), "--steps", "200", "--peer-repeats", "3",
               "--json", str(quiet_json)])  # fmt: skip
    assert rc == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and "| 60 | " in quiet.out
    # the same report, apart from the timings
    assert [line.split("|")[1] for line in quiet.out.splitlines() if line.startswith("|")] == [
        line.split("|")[1] for line in out.splitlines() if line.startswith("|")
    ]
    a, b = json.loads(out_json.read_text()), json.loads(quiet_json.read_text())
    assert a.keys() == b.keys() and a["results"].keys() == b["results"].keys()


def test_bench_command_rejects_bad_input(tmp_path, capsys):
    assert main(["bench", "--model", str(tmp_path / "absent.npz")]) == 1
    assert "error: model file absent.npz: no such file" in capsys.readouterr().err


def test_synthetic_benchmark_models_of_both_inputs(panda_pair):
    """The runtime benchmark's synthetic models: exact size, both inputs, and a short closed
    loop of the controller on them is solved at every step."""
    from multiarm_sca.bench import ClosedLoop, synthetic_model

    for distances, n_in in ((False, 36), (True, 72)):
        model = synthetic_model(panda_pair, 120, seed=1, distances=distances)
        assert model.n_support == 120 and model.n_features == n_in
        assert len(model.distance_pairs) == (36 if distances else 0)
        loop = ClosedLoop(panda_pair, [model], steps=30)
        loop.run(30)
        r = loop.result()
        assert r["status"] == {"solved": 30}
        assert r["step"]["total"]["n"] == 30


def test_a_failing_pink_step_is_reported_as_the_peer_s_failure(panda_pair, monkeypatch):
    """pink raising NoSolutionFound at the peers' configuration gives an error row, not a crash
    of the benchmark; an error of our own code still propagates."""
    from pink.exceptions import NoSolutionFound

    from multiarm_sca.bench import peers

    def no_solution(*args, **kwargs):
        raise NoSolutionFound("QP", None)

    monkeypatch.setattr(peers, "time_coal_distance", lambda *a, **k: {"median": 1.0})
    monkeypatch.setattr(peers, "time_svc", lambda *a, **k: {"median": 1.0})
    monkeypatch.setattr(peers, "time_pink", no_solution)
    monkeypatch.setattr(peers, "time_mink", lambda *a, **k: {"median": 1.0})
    out = peers.time_peers(panda_pair, [10], repeats=5)
    assert "NoSolutionFound" in out["pink"]["error"]

    def ours(*args, **kwargs):
        raise ZeroDivisionError

    monkeypatch.setattr(peers, "time_pink", ours)
    with pytest.raises(ZeroDivisionError):
        peers.time_peers(panda_pair, [10], repeats=5)


def test_pink_peer_on_a_task_frame_name_pink_cannot_address(monkeypatch):
    """The Z1's task frame is a link and a joint of one name: pink's frame lookup by name
    fails, and the peer row says why instead of ending the benchmark."""
    from multiarm_sca.bench import peers
    from multiarm_sca.scene import load_scene

    z1 = load_scene("examples/scenes/z1-pair.toml")
    convex = peers.convex_scene(z1)
    with pytest.raises(peers.PeerUnavailable, match="task frame 'z1-a/gripperStator'"):
        peers.time_pink(convex, z1.home, repeats=1)
    monkeypatch.setattr(peers, "time_coal_distance", lambda *a, **k: {"median": 1.0})
    monkeypatch.setattr(peers, "time_svc", lambda *a, **k: {"median": 1.0})
    out = peers.time_peers(z1, [10], repeats=5)
    assert "addresses frames by name" in out["pink"]["error"]
