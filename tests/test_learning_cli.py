"""``multiarm-sca train`` and ``multiarm-sca evaluate`` end to end on small datasets."""

import json

import numpy as np
import pytest

from _learning_helpers import balanced_4k, make_dataset  # noqa: F401 (fixture)
from multiarm_sca.cli import main
from multiarm_sca.learning.calibration import calibrate_offset, offset_curve
from multiarm_sca.learning.metrics import classification_metrics
from multiarm_sca.runtime import load_model
from multiarm_sca.runtime.model_file import read_model_file
from multiarm_sca.sampling import open_dataset


@pytest.fixture(scope="module")
def sets(tmp_path_factory, balanced_4k):  # noqa: F811
    d = tmp_path_factory.mktemp("cli")
    return {
        "train": balanced_4k,
        "uniform": make_dataset(d / "uni.zarr", "uniform", 3000, seed=12, features=False),
        "dir": d,
    }


def test_train_then_evaluate(sets, capsys, panda_pair):
    d = sets["dir"]
    model = d / "m.npz"
    rc = main(
        [
            "train",
            "--dataset",
            str(sets["train"]),
            "--budget",
            "100",
            "--out",
            str(model),
            "--quiet",
            "--calibration-fraction",
            "0.25",
            "--calibrate-target",
            "0.01",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "100 basis vectors" in out and "calibration on 1000 rows" in out
    mf = read_model_file(model)
    assert mf.n_support == 100 and mf.offset >= 0.0
    cal = mf.metadata["calibration"]
    assert cal["after"]["missed_collision_rate"] <= 0.01
    assert mf.metadata["n_train"] + mf.metadata["n_calibration"] + mf.metadata["n_test"] == 4000

    small = d / "m50.npz"
    assert (
        main(
            [
                "train",
                "--dataset",
                str(sets["train"]),
                "--budget",
                "50",
                "--out",
                str(small),
                "--quiet",
                "--gamma",
                "0.05",
                "--C",
                "3",
            ]
        )
        == 0
    )
    assert read_model_file(small).rbf_gamma == 0.05
    report = d / "r.json"
    plots = d / "plots"
    rc = main(
        [
            "evaluate",
            "--model",
            str(small),
            "--model",
            str(model),
            "--dataset",
            str(sets["uniform"]),
            "--dataset",
            str(sets["train"]),
            "--json",
            str(report),
            "--plots",
            str(plots),
        ]
    )
    assert rc == 0
    cap = capsys.readouterr()
    table = cap.out
    assert "missed_collision" in table and "uniform uni" in table
    # progress on stderr: 2 datasets loaded, 2 models × 2 datasets evaluated, then the plots
    assert "evaluate" in cap.err and "6/6" in cap.err and "evaluate plots" in cap.err
    doc = json.loads(report.read_text())
    quiet_argv = ["-q", "evaluate", "--model", str(small), "--model", str(model)]
    quiet_argv += ["--dataset", str(sets["uniform"]), "--dataset", str(sets["train"])]
    assert main([*quiet_argv, "--json", str(report)]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == ""
    shown = table[table.rindex(f"model {small}:") :].splitlines()  # after the train output
    assert quiet.out.splitlines() == [x for x in shown if not x.startswith("plot ")]
    assert json.loads(report.read_text()) == doc
    ds = open_dataset(sets["uniform"])
    gm = load_model(model, panda_pair)
    expected = classification_metrics(ds.label, gm.gamma_batch(ds.q.astype(float)) - 1.0)
    got = doc["models"][1]["metrics"]["uniform uni"]
    for k in ("missed_collision_rate", "false_alarm_rate", "accuracy", "n_collided"):
        assert got[k] == pytest.approx(expected[k], nan_ok=True)
    for name in ("gamma_slice.png", "calibration_curve.png", "accuracy_vs_budget.png"):
        assert (plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_inputs_give_one_line_errors(sets, capsys):
    d = sets["dir"]
    assert main(["train", "--dataset", str(d / "missing.zarr"), "--out", str(d / "x.npz")]) == 1
    assert "error:" in capsys.readouterr().err
    assert (
        main(
            [
                "train",
                "--dataset",
                str(sets["train"]),
                "--out",
                str(d / "x.npz"),
                "--pair",
                "left,left",
            ]
        )
        == 2  # a usage error
    )
    assert "two different arms" in capsys.readouterr().err
    args = ["train", "--dataset", str(sets["train"]), "--out", str(d / "x.npz"), "--pair", "0,2"]
    assert main(args) == 1
    assert "no arm 2" in capsys.readouterr().err
    assert main(["evaluate", "--model", str(d / "none.npz"), "--dataset", str(sets["train"])]) == 1
    assert "none.npz" in capsys.readouterr().err


def test_calibration_offset_is_the_smallest_safe_one(rng):
    y = np.where(rng.random(5000) < 0.5, -1, 1)
    h = rng.normal(0, 1, 5000) + 1.5 * y
    c = calibrate_offset(h, y, target=0.01)
    hc = h[y < 0]
    assert np.mean(hc > c.offset) <= 0.01
    assert np.mean(hc > c.offset - 1e-9) > 0.01  # any smaller offset misses more
    assert c.after["false_alarm_rate"] >= c.before["false_alarm_rate"]
    curve = offset_curve(h, y, offsets=np.array([0.0, c.offset]))
    assert curve["missed"][1] == pytest.approx(c.after["missed_collision_rate"])
    assert curve["false_alarm"][0] == pytest.approx(c.before["false_alarm_rate"])
    # a model that is already safe needs no offset
    assert calibrate_offset(np.where(y < 0, -1.0, 1.0), y, 0.001).offset == 0.0


def test_train_chooses_the_input_on_held_out_rows(sets, capsys, panda_pair):
    """``--input auto`` (the default) fits the proximities and the points + distances on the
    same rows and keeps the one with the better held-out balanced accuracy (its scores in the
    metadata); ``--input proximities`` writes λ; both load and give the estimator's Γ."""
    from multiarm_sca.learning.data import DataRequest, derive_input, load_pair_data
    from multiarm_sca.learning.workflow import AUTO_INPUTS, choose_input

    d = sets["dir"]
    auto = d / "auto.npz"
    argv = ["train", "--dataset", str(sets["train"]), "--budget", "60", "--quiet"]
    assert main([*argv, "--out", str(auto)]) == 0
    out = capsys.readouterr().out
    assert "--input auto" in out and "chosen input:" in out
    mf = read_model_file(auto)
    choice = mf.metadata["input_choice"]
    assert sorted(choice["scores"]) == sorted(AUTO_INPUTS)
    best = max(choice["scores"].values())
    assert choice["scores"][choice["chosen"]] == best and mf.metadata["input"] == choice["chosen"]
    assert (mf.proximity_length > 0) == (choice["chosen"] == "proximities")
    prox = d / "prox.npz"
    assert (
        main([*argv, "--input", "proximities", "--proximity-length", "0.2", "--out", str(prox)])
        == 0
    )
    pm = read_model_file(prox)
    assert (
        pm.proximity_length == 0.2 and pm.n_features == 36 and pm.metadata["input"] == "proximities"
    )
    model = load_model(prox, panda_pair)
    ds = open_dataset(sets["uniform"])
    Q = ds.q[:50].astype(float)
    assert np.isfinite(model.gamma_batch(Q)).all()
    # the selection on a subsample: the chosen input is then trained on all rows
    data = load_pair_data(sets["train"], request=DataRequest())
    c = choose_input(data, 0.1, select_rows=1500, budget=40, n_jobs=1)
    assert c.outcome is None and c.data.X.shape[0] == 4000
    assert c.data.X.shape[1] == (36 if c.name == "proximities" else 72)
    np.testing.assert_allclose(
        derive_input(data, "proximities", 0.1).X[:, 3], np.exp(-data.X[:, 36 + 3] / 0.1), rtol=1e-6
    )
    assert derive_input(data, "points", 0.1).X.shape[1] == 36


SOLVER_LINES = ("round=", "newton_s=", "n_working=")


def test_train_is_quiet_by_default_and_shows_the_solver_with_verbose(sets, capsys):
    """By default one bar per fit on stderr and no solver lines anywhere; -v adds the
    per-round lines (on stderr); -q shows no bar but still the calibration warning."""
    d = sets["dir"]
    argv = ["train", "--dataset", str(sets["train"]), "--budget", "30", "--input", "proximities"]
    assert main([*argv, "--out", str(d / "q0.npz")]) == 0
    default = capsys.readouterr()
    assert not any(s in default.out + default.err for s in SOLVER_LINES)
    assert "pass 1:" not in default.err  # no per-pass bars
    assert "fit:" in default.err and "100%" in default.err  # the one bar, filled
    assert "\r" not in default.out

    assert main(["-v", *argv, "--out", str(d / "q1.npz")]) == 0
    verbose = capsys.readouterr()
    assert all(s in verbose.err for s in SOLVER_LINES) and "round=1 " in verbose.err
    assert not any(s in verbose.out for s in SOLVER_LINES)
    # the same model either way: the output only is quieter
    assert read_model_file(d / "q0.npz").offset == read_model_file(d / "q1.npz").offset

    assert main(["-q", *argv, "--out", str(d / "q2.npz")]) == 0
    quiet = capsys.readouterr()
    assert "fit:" not in quiet.err and not any(s in quiet.err for s in SOLVER_LINES)
    # 4000 rows, 5 % for calibration: about 100 collided rows, far from the 2995 of 0.001
    cal = read_model_file(d / "q2.npz").metadata["calibration"]
    assert cal["rows_needed"] == 2995 and not cal["supported"]
    assert 0 < cal["n_collided"] < 2995
    assert f"{cal['n_collided']} collided of 2995 needed, too few" in quiet.out
    assert quiet.err.count("\n") == 1  # the warning, one line, also with -q
    assert f"has {cal['n_collided']} collided rows" in quiet.err and "n ≥ 2995" in quiet.err


def test_calibration_rows_needed_follow_the_rule_of_three(rng):
    from multiarm_sca.learning.calibration import (
        CONFIDENCE,
        rows_needed,
        smallest_target,
        support_message,
    )

    for target in (0.1, 0.01, 0.001, 1e-4):
        n = rows_needed(target)
        # the smallest n at which a calibration with no miss shows rate ≤ target (95 %)
        assert (1 - target) ** n <= 1 - CONFIDENCE < (1 - target) ** (n - 1)
        if target <= 0.01:  # the rule of three: −ln(0.05) = 3.0, −ln(1 − t) ≈ t
            assert n == pytest.approx(3.0 / target, rel=0.01)
        assert smallest_target(n) <= target < smallest_target(n - 1)
    assert rows_needed(0.001) == 2995 and rows_needed(0.0) == 0
    with pytest.raises(Exception, match="target"):
        rows_needed(1.0)

    def calibrate(n_collided: int, target: float):
        y = np.r_[-np.ones(n_collided, int), np.ones(500, int)]
        h = rng.normal(0, 1, y.size) + 1.5 * y
        return calibrate_offset(h, y, target)

    enough = calibrate(300, 0.01)  # 299 needed
    assert enough.supported and support_message(enough) is None
    few = calibrate(298, 0.01)
    assert not few.supported and few.n_collided == 298 and few.rows_needed == 299
    text = support_message(few, n_rows=2000, fraction=0.1)
    assert "298 collided rows" in text and "n ≥ 299" in text
    # 298 collided rows at fraction 0.1: 299 are had at a fraction of 0.1 · 299/298
    assert "--calibration-fraction 0.11" in text
    assert "any --calibration-fraction" in support_message(calibrate(10, 0.001), 3000, 0.05)
    assert calibrate(5, 0.0).supported  # target 0: the largest collided value, no rate claimed


def test_evaluate_explains_a_boundary_set_and_skips_empty_plots(sets, capsys, panda_pair):
    from multiarm_sca.learning.evaluation import ModelResult, calibration_curves

    d = sets["dir"]
    boundary = make_dataset(d / "bnd.zarr", "boundary", 200, seed=13, features=False)
    model = d / "mb.npz"
    argv = ["-q", "train", "--dataset", str(sets["train"]), "--budget", "30"]
    assert main([*argv, "--input", "proximities", "--out", str(model)]) == 0
    capsys.readouterr()
    report = d / "rb.json"
    assert main(["-q", "evaluate", "--model", str(model), "--dataset", str(boundary),
                 "--json", str(report)]) == 0  # fmt: skip
    out = capsys.readouterr().out
    m = json.loads(report.read_text())["models"][0]["metrics"]["boundary bnd"]
    p = m["boundary_pairs"]
    assert p["pairs"] == 100 and m["boundary_tol"] == pytest.approx(1e-3)
    assert p["both_collided"] + p["both_free"] + p["split"] + p["reversed"] == 100
    # a free row called collided is the free end of a pair whose verdict is "collided"
    assert m["false_alarm_rate"] == pytest.approx((p["both_collided"] + p["reversed"]) / 100)
    assert m["missed_collision_rate"] == pytest.approx((p["both_free"] + p["reversed"]) / 100)
    note = " ".join(out.split())
    assert "boundary bnd: a boundary set" in note and "at most 0.001 rad apart" in note
    assert f"Of its 100 pairs, Γ ≤ 1 at both ends in {p['both_collided']}" in note
    assert "false alarms met in use are those of a uniform or balanced set" in note

    # the calibration curve: nothing to draw when no collided row has h > 0 before the offset
    y = np.array([-1, -1, 1, 1])
    safe = ModelResult("m", 10, 0.0, {}, h_values={"s": (np.array([-0.5, -0.1, 0.2, 0.4]), y)})
    curves, why = calibration_curves(safe)
    assert curves == {} and "all 2 collided configurations" in why
    one_class = ModelResult("m", 10, 0.0, {}, h_values={"s": (np.ones(3), np.ones(3))})
    assert "both free and collided" in calibration_curves(one_class)[1]
    # two sets share one offset range, up to the largest collided h before the offset
    risky = ModelResult(
        "m", 10, 0.2, {}, h_values={"a": (np.array([0.3, -0.5, 0.4, 1.0]), y), **safe.h_values}
    )
    curves, why = calibration_curves(risky)
    assert why == "" and set(curves) == {"a", "s"}
    assert curves["a"]["offset"][-1] == pytest.approx(0.5)  # 0.3 + the offset 0.2
    np.testing.assert_array_equal(curves["a"]["offset"], curves["s"]["offset"])
    assert curves["a"]["missed"][0] == pytest.approx(0.5) and curves["a"]["missed"][-1] == 0
