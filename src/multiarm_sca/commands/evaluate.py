"""``multiarm-sca evaluate``: metrics of Γ models on test datasets, JSON report and plots."""

from __future__ import annotations

import argparse

from multiarm_sca.commands.arguments import count

DESCRIPTION = """\
Evaluate exported Γ models (multiarm-sca train) on labelled datasets: missed_collision_rate
(collided configurations with Γ > 1), false_alarm_rate (free ones with Γ ≤ 1) and accuracy,
per dataset, with Γ computed by the runtime's evaluator (load_model checks the scene).

Typical test sets: uniform (i.i.d. in the joint limits, ~99 % free), balanced and boundary
band (dataset generate --sampler uniform|balanced|boundary, with seeds other than training).

Clearance models (train --kind clearance) are evaluated against the exact clearance stored
in the datasets (dataset generate --clearance): mean and 99th-percentile error [mm] on the
near-surface rows (true clearance 0–50 mm) and on all rows, and missed_at_margin (in contact
among those predicted at or above the model's margin); --plots writes clearance_scatter.png
(predicted against true clearance).

--plots DIR writes PNGs: gamma_slice.png (Γ over joint 1 of each arm, the other joints fixed,
with the exact collided region), calibration_curve.png (missed collision and false alarm over
the offset, on each dataset) and, with several --model of different budgets,
accuracy_vs_budget.png. A plot with nothing to draw (e.g. no collided configuration with
Γ > 1 at offset 0: the calibration curve has no range) is not written; the output says why.

A boundary set (--sampler boundary) is made of pairs of a free and a collided configuration
within --tol of each other across the contact surface: half its rows are collided by
construction and both rows of a pair get nearly the same Γ, so its false_alarm ≈ 1 −
missed_collision. The output counts its pairs by Γ's verdicts and says what the number
means (on which side of contact Γ = 1 lies, not the false alarms met in use).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="metrics of Γ models on test datasets (table, JSON, plots)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model",
        action="append",
        required=True,
        help="model file (repeat to compare models, e.g. budgets)",
    )
    p.add_argument(
        "--dataset", action="append", required=True, help="test dataset directory (repeatable)"
    )
    p.add_argument("--scene", help="scene name or TOML (default: the model's scene)")
    p.add_argument(
        "--json", dest="json_out", help="write the metrics to this JSON file (- for stdout)"
    )
    p.add_argument("--plots", help="write PNG figures into this directory")
    p.add_argument("--max-points", type=count, help="use only the first N rows of each dataset")
    p.set_defaults(func=_evaluate)


def _evaluate(args: argparse.Namespace) -> int:
    from multiarm_sca.commands.common import write_json
    from multiarm_sca.errors import UsageError
    from multiarm_sca.learning.evaluation import evaluate_models
    from multiarm_sca.outputs import check_output_dir, check_output_file
    from multiarm_sca.runtime.model_file import file_kind, read_arrays

    if args.json_out and args.json_out != "-":  # before any work
        check_output_file(args.json_out, "--json")
    if args.plots:
        check_output_dir(args.plots, "--plots")
    kinds = {file_kind(read_arrays(m), m) for m in args.model}
    if kinds == {"clearance"}:
        return _evaluate_clearance(args)
    if len(kinds) > 1:
        raise UsageError("evaluate Γ and clearance models in separate calls")
    report = evaluate_models(args.model, args.dataset, args.scene, args.max_points)
    print(report.table())
    if args.json_out:
        where = write_json(args.json_out, report.to_json())
        print(f"\nmetrics written to {where}")
    if args.plots:
        from multiarm_sca.progress import progress

        with progress(1, "evaluate plots", unit="step") as bar:
            bar.step(f"figures into {args.plots}")
            paths = report.plot(args.plots)
            bar.advance()
        for path in paths:
            print(f"plot {path}")
        for name, why in report.skipped.items():
            print(f"no plot {name}: {why}")
    return 0


def _evaluate_clearance(args: argparse.Namespace) -> int:
    from multiarm_sca.commands.common import write_json
    from multiarm_sca.learning.clearance import evaluate_clearance_models

    report = evaluate_clearance_models(args.model, args.dataset, args.scene, args.max_points)
    print(report.table())
    if args.json_out:
        where = write_json(args.json_out, report.metrics)
        print(f"\nmetrics written to {where}")
    if args.plots:
        for path in report.plot(args.plots):
            print(f"plot {path}")
    return 0
