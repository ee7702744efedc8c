"""The pipeline command runs the whole chain (smoke preset) and writes its report."""

from __future__ import annotations

import json

from multiarm_sca.cli import main


def test_pipeline_smoke_writes_report_model_and_closed_loop(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["pipeline", "--preset", "smoke", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    for step in (
        "dataset (train)",
        "train",
        "evaluate",
        "simulate",
        "simulate (near field)",
        "bench",
    ):
        assert f"| {step} |" in report
    assert "| all | on |" in report and "![swap-0](plots/swap-0.png)" in report
    assert (out / "models" / "smoke-b100.npz").stat().st_size > 1000
    rows = json.loads((out / "closed_loop.json").read_text())
    by = {(r["scenario"], r["sca"]): r for r in rows}
    assert by[("all", True)]["episodes"] == 4 and by[("all", False)]["episodes"] == 4
    assert (out / "plots" / "moving-0.png").exists()
    # the default controller (the near field, no model): close work and the adversarial four
    near = {
        (r["scenario"], r["sca"]): r
        for r in json.loads((out / "closed_loop_near_field.json").read_text())
    }
    assert near[("close-work", True)]["episodes"] == 1 and near[("all", True)]["episodes"] == 5
    assert near[("all", True)]["collisions"] == 0
    cap = capsys.readouterr()
    assert "pipeline finished" in cap.out
    # one header line per step of the chain (4 datasets, train, evaluate, simulate ×2,
    # bench), on stderr only
    assert "pipeline" in cap.err and "9/9" in cap.err and "\r" not in cap.out
    headers = [x for x in cap.err.replace("\r", "\n").splitlines() if "pipeline step" in x]
    assert len(headers) == 9
    assert headers[0].startswith("pipeline step 1/9: dataset (train) (")
    assert headers[4].startswith("pipeline step 5/9: train (")
    assert headers[8].startswith("pipeline step 9/9: bench (")
    # the steps run without --quiet and show their own bars, the generation's and the fit's
    assert "--quiet" not in report
    assert "balanced train.zarr:" in cap.err and "fit proximities:" in cap.err
    assert "round=" not in cap.err + cap.out  # no solver lines without -v
    # the calibration on the smoke preset's 100 rows cannot measure 0.001: said in the report
    assert "too few to measure the target" in report
