"""Runtime benchmark: control-step breakdown at 1000/2000/3000/4000 support vectors on
panda-pair, side by side with coal distances, scikit-learn SVC and a pink barrier IK step.

    .venv/bin/python benchmarks/runtime.py            # 10 000 steps per size, both inputs
    .venv/bin/python benchmarks/runtime.py --quick    # 2 000 steps, 1000 and 3000 SVs
    .venv/bin/python benchmarks/runtime.py --input points

Synthetic models (scaled inputs of random configurations, random coefficients) give the sizes
exactly, for both model inputs: the 36 key-point coordinates ("points") and the 72 values with
the inter-arm distances ("points+distances"); ``multiarm-sca bench --model M`` runs the same
measurements on a real model.
"""

from __future__ import annotations

import argparse
import platform

from multiarm_sca.bench import (
    benchmark_models,
    format_report,
    machine_note,
    synthetic_model,
)
from multiarm_sca.scene import load_scene


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and sizes")
    parser.add_argument("--steps", type=int, default=None, help="override the step count")
    parser.add_argument(
        "--input",
        choices=("both", "points", "points+distances"),
        default="both",
        help="model input of the synthetic models (default both, one table each)",
    )
    args = parser.parse_args()
    sizes = (1000, 3000) if args.quick else (1000, 2000, 3000, 4000)
    steps = args.steps or (2000 if args.quick else 10000)
    scene = load_scene("panda-pair")
    inputs = ("points", "points+distances") if args.input == "both" else (args.input,)
    print(f"{platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(machine_note())
    for k, name in enumerate(inputs):
        dist = name == "points+distances"
        models = {n: synthetic_model(scene, n, seed=n, distances=dist) for n in sizes}
        repeats = (50 if args.quick else 300) if k == 0 else None  # peers once
        results, peers = benchmark_models(scene, models, steps, repeats)
        n_in = models[sizes[0]].n_features
        print(f"\n### model input: {name} ({n_in} values)\n")
        print(format_report(scene, results, peers, 3000))
    print()
    print(machine_note())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
