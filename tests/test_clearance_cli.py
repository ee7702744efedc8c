"""``dataset generate --clearance``, ``train --kind clearance`` and ``evaluate`` end to end."""

import json

import pytest

from multiarm_sca.cli import main
from multiarm_sca.runtime import ClearanceModel, load_model
from multiarm_sca.sampling import open_dataset


@pytest.fixture(scope="module")
def ns(tmp_path_factory):
    d = tmp_path_factory.mktemp("clr")
    out = d / "ns.zarr"
    argv = ["dataset", "generate", "--sampler", "near-surface", "--n", "240", "--seed", "4"]
    argv += ["--out", str(out), "--clearance", "--clearance-cap", "0.15", "--workers", "1"]
    assert main(argv) == 0
    return d, out


def test_generate_train_evaluate(ns, capsys, panda_pair):
    d, data = ns
    ds = open_dataset(data)
    assert ds.has_clearance and ds.attrs["clearance_cap"] == 0.15
    assert ds.attrs["sampler"] == "near-surface"
    model = d / "c.npz"
    argv = ["train", "--kind", "clearance", "--dataset", str(data), "--out", str(model)]
    assert main([*argv, "--preset", "smoke", "--calibration-fraction", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "clearance model" in out and "calibration: offset" in out
    m = load_model(model, panda_pair)
    assert isinstance(m, ClearanceModel) and m.cap == 0.15
    assert m.model_file.metadata["calibration"]["after"]["missed_at_margin"] <= 0.001
    report = d / "r.json"
    argv = ["evaluate", "--model", str(model), "--dataset", str(data), "--json", str(report)]
    assert main([*argv, "--plots", str(d / "plots")]) == 0
    out = capsys.readouterr().out
    assert "near MAE" in out and (d / "plots" / "clearance_scatter.png").is_file()
    metrics = json.loads(report.read_text())[str(model)][str(data)]
    assert metrics["n"] == 240 and metrics["clearance_mae_mm"] >= 0


def test_bad_clearance_arguments(ns, capsys):
    d, data = ns
    argv = ["dataset", "generate", "--n", "10", "--out", str(d / "x.zarr")]
    assert main([*argv, "--clearance-cap", "0.1"]) == 2  # usage errors
    assert "needs --clearance" in capsys.readouterr().err
    assert main([*argv, "--clearance", "--clearance-cap", "-1"]) == 2
    assert "--clearance-cap" in capsys.readouterr().err
    model = d / "c2.npz"
    argv = ["train", "--kind", "clearance", "--dataset", str(data), "--out", str(model)]
    assert main([*argv, "--margin", "-0.01"]) == 2  # a usage error
    assert "--margin" in capsys.readouterr().err
