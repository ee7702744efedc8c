"""Training benchmark: the project's BudgetedSVC against scikit-learn's SVC (libSVM) on the
same data — training time, peak memory, support/basis vectors, and the metrics on the uniform,
balanced and boundary-band test sets (raw, and after the conservative calibration).

Each run is a separate process (peak memory = its ru_maxrss, including the loaded data).

    .venv/bin/python benchmarks/training.py            # 100k, 1M, 5.4M × budgets 1000/2000/3000
    .venv/bin/python benchmarks/training.py --quick    # 20k, 100k × budgets 500/1000
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

from multiarm_sca.commands.train import add_input_argument
from multiarm_sca.learning.data import INPUTS

#: the input column of the table
SHORT = {INPUTS[0]: "prox", INPUTS[1]: "p+d", INPUTS[2]: "p"}

TESTS = {
    "uniform": "datasets/test-uniform.zarr",
    "balanced": "datasets/test-balanced.zarr",
    "boundary": "datasets/test-boundary.zarr",
}


def run_one(cfg: dict) -> dict:
    """One fit + calibration + test-set metrics (runs in the worker process)."""
    from multiarm_sca.learning.baseline import SubsampleSVC
    from multiarm_sca.learning.data import DataRequest, input_name, load_pair_data
    from multiarm_sca.learning.evaluation import evaluate_models
    from multiarm_sca.learning.metrics import classification_metrics
    from multiarm_sca.learning.workflow import default_gamma, train_pair_model

    t0 = time.perf_counter()
    request = DataRequest(
        max_points=cfg["n"],
        columns=cfg.get("input", input_name(False)),
        proximity_length=cfg.get("proximity_length", DataRequest.proximity_length),
        allow_incomplete=cfg["allow_incomplete"],
    )
    data = load_pair_data(cfg["dataset"], request=request)
    load_s = time.perf_counter() - t0
    gamma = cfg["gamma"] or default_gamma(data.X.shape[1])  # the same γ for both methods
    est = None
    if cfg["method"] == "SVC":
        est = SubsampleSVC(max_samples=cfg["n"], gamma=gamma, C=cfg["C"], random_state=0)
    o = train_pair_model(
        data,
        budget=cfg["budget"],
        gamma=gamma,
        C=cfg["C"],
        calibrate_target=cfg["target"],
        n_jobs=cfg["jobs"],
        estimator=est,
        out=cfg["model"],
    )
    res = {
        **cfg,
        "n_rows": int(data.X.shape[0]),
        "n_train": o.n_train,
        "n_basis": int(o.estimator.n_basis_),
        "fit_s": o.fit_seconds,
        "load_s": load_s,
        "offset": o.offset,
        "raw": {},
        "calibrated": {},
        "history": getattr(o.estimator, "history_", None),
    }
    scene = data.scene
    del data
    # the test metrics of the exported model, with Γ from the runtime (h − offset = Γ − 1)
    report = evaluate_models([cfg["model"]], list(cfg["tests"].values()), scene)
    for name, (h, y) in zip(cfg["tests"], report.results[0].h_values.values(), strict=True):
        res["raw"][name] = classification_metrics(y, h + o.offset)
        res["calibrated"][name] = classification_metrics(y, h)
    res["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return res


def _spawn(cfg: dict) -> dict:
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", json.dumps(cfg)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"run {cfg['method']} n={cfg['n']} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _table(rows: list[dict], kind: str) -> str:
    head = (
        f"{'method':<12}{'input':>7}{'N':>9}{'budget':>7}{'SVs':>6}{'fit s':>8}{'×SVC':>7}"
        f"{'peak MB':>9}" + "".join(f"  {s + ' acc/miss/fa':>24}" for s in TESTS)
    )
    lines = [head, "-" * len(head)]
    svc_time = {r["n"]: r["fit_s"] for r in rows if r["method"] == "SVC"}
    for r in rows:
        ratio = r["fit_s"] / svc_time[r["n"]] if r["n"] in svc_time else float("nan")
        line = (
            f"{r['method']:<12}{SHORT.get(r.get('input', ''), 'p'):>7}"
            f"{r['n_train']:>9}{r['budget'] if r['method'] != 'SVC' else '-':>7}"
            f"{r['n_basis']:>6}{r['fit_s']:>8.1f}{ratio:>7.2f}{r['peak_mb']:>9.0f}"
        )
        for s in TESTS:
            m = r[kind].get(s)
            line += (
                f"  {m['accuracy']:>8.4f}/{m['missed_collision_rate']:.4f}/"
                f"{m['false_alarm_rate']:.4f}"
                if m
                else f"  {'-':>24}"
            )
        lines.append(line)
    return "\n".join(lines)


def plot_budget_curves(rows: list[dict], out_dir: str) -> list[Path]:
    """accuracy_vs_budget-N<n>.png for every training size with several budgets."""
    from multiarm_sca.learning.plots import plot_accuracy_vs_budget

    paths = []
    for n in sorted({r["n"] for r in rows}):
        rs = [r for r in rows if r["n"] == n and r["method"] == "BudgetedSVC"]
        if len(rs) > 1:
            paths.append(
                plot_accuracy_vs_budget(
                    Path(out_dir) / f"accuracy_vs_budget-N{n}.png",
                    [r["n_basis"] for r in rs],
                    {s: [r["raw"][s] for r in rs] for s in TESTS if s != "boundary"},
                )
            )
    return paths


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small sizes and budgets")
    p.add_argument("--dataset", default="datasets/paper-balanced.zarr")
    p.add_argument("--sizes", help="comma-separated training sizes (rows read)")
    p.add_argument("--budgets", help="comma-separated budgets")
    p.add_argument(
        "--full-budgets-max-n",
        type=int,
        default=1_000_000,
        help="above this N only the largest budget runs (default 1M)",
    )
    p.add_argument("--svc-max", type=int, default=100_000, help="largest N for SVC")
    add_input_argument(p)
    p.set_defaults(input=INPUTS[1])  # one input per run here: the key points and distances
    p.add_argument(
        "--gamma", type=float, help="RBF γ (default 2.16 / n_inputs: 0.03 with distances, 0.06)"
    )
    p.add_argument("--C", type=float, default=10.0)
    p.add_argument("--target", type=float, default=0.001, help="calibration target")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="read only the finished chunks of a dataset still being generated",
    )
    p.add_argument("--json", default="benchmarks/out/training-results.json")
    p.add_argument("--models", default="models", help="folder for the fitted models")
    p.add_argument("--plots", help="write accuracy-vs-budget PNGs into this folder")
    p.add_argument("--replot", metavar="JSON", help="only redo the tables and plots of a run")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(run_one(json.loads(args.worker))))
        return 0
    if args.replot:
        rows = [r for f in args.replot.split(",") for r in json.loads(Path(f).read_text())]
        _report(rows, args)
        return 0
    sizes = [
        int(float(s))
        for s in (args.sizes or ("20e3,100e3" if args.quick else "100e3,1e6,5.4e6")).split(",")
    ]
    budgets = [
        int(b)
        for b in (args.budgets or ("500,1000" if args.quick else "1000,2000,3000")).split(",")
    ]
    if args.quick:
        args.svc_max = min(args.svc_max, 20_000)
    base = {
        "dataset": args.dataset,
        "gamma": args.gamma,
        "input": args.input,
        "proximity_length": args.proximity_length,
        "C": args.C,
        "target": args.target,
        "jobs": args.jobs,
        "allow_incomplete": args.allow_incomplete,
        "tests": TESTS,
    }
    tag = {INPUTS[0]: "prox-", INPUTS[1]: "dist-"}.get(args.input, "")
    rows = []
    for n in sizes:
        plan = [("SVC", 0)] if n <= args.svc_max else []
        bl = budgets if n <= args.full_budgets_max_n else budgets[-1:]
        plan += [("BudgetedSVC", b) for b in bl]
        for method, b in plan:
            cfg = {
                **base,
                "method": method,
                "n": n,
                "budget": b,
                "model": f"{args.models}/bench-{method.lower()}-{tag}{n}-{b}.npz",
            }
            print(f"running {method} N={n} budget={b or '-'} ...", flush=True)
            r = _spawn(cfg)
            print(
                f"  fit {r['fit_s']:.1f} s, {r['n_basis']} vectors, peak {r['peak_mb']:.0f} MB, "
                f"balanced acc {r['raw']['balanced']['accuracy']:.4f}",
                flush=True,
            )
            rows.append(r)
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(rows, indent=1))
    _report(rows, args)
    print(f"\nresults in {args.json}")
    return 0


def _report(rows: list[dict], args) -> None:
    print("\nuncalibrated (offset 0): accuracy / missed_collision_rate / false_alarm_rate")
    print(_table(rows, "raw"))
    print(f"\ncalibrated (offset on a 5 % calibration split, target {args.target}):")
    print(_table(rows, "calibrated"))
    if args.plots:
        for path in plot_budget_curves(rows, args.plots):
            print(f"plot {path}")


if __name__ == "__main__":
    sys.exit(main())
