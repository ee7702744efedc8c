"""``multiarm-sca bench``: time the control step of a model, side by side with its peers.

Per-step breakdown (φ and Jacobians, Γ + ∇Γ, QP update, solve, total; median, p99, max) of
:class:`~multiarm_sca.runtime.SelfCollisionController` over a closed-loop trajectory, and in the
same run ``GammaModel.gamma_and_grad`` and the peers of :mod:`multiarm_sca.bench.peers`. The
measurements live in :mod:`multiarm_sca.bench`; this module parses and prints.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="time the control step of a model against coal, scikit-learn and pink",
        description=(
            "Run the self-collision controller with MODEL in closed loop for --steps steps "
            "and print the per-step breakdown (φ and Jacobians, Γ + ∇Γ, QP update, solve, "
            "total: median / p99 / max in µs), then the peers in the same run: exact coal "
            "distance between the arms (meshes, convex hulls), scikit-learn "
            "SVC.decision_function with the same number of support vectors, and one pink "
            "SelfCollisionBarrier IK step (needs the 'bench' extra: pin-pink, qpsolvers)."
        ),
    )
    p.add_argument("--model", required=True, type=Path, help="model file (.npz, format v2 or v1)")
    p.add_argument(
        "--scene",
        default=None,
        help="scene name or TOML file (default: the scene named in the model's metadata)",
    )
    p.add_argument(
        "--steps", type=int, default=10000, help="closed-loop controller steps (default: 10000)"
    )
    p.add_argument(
        "--peer-repeats",
        type=int,
        default=200,
        help="timed calls per peer, 0 skips the peers (default: 200)",
    )
    p.add_argument(
        "--precision",
        choices=("float32", "float64"),  # runtime.gamma.PRECISIONS (not imported by --help)
        default="float32",
        help="precision of Γ and ∇Γ in the controller (default float32; gamma_and_grad is "
        "timed in it and in float64)",
    )
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        help="also write the numbers to this JSON file (- for stdout)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from multiarm_sca.bench import benchmark_models, format_report, machine_note
    from multiarm_sca.commands.common import write_json
    from multiarm_sca.errors import UsageError
    from multiarm_sca.runtime import GammaModel, read_model_file
    from multiarm_sca.runtime.model_file import scene_of_model
    from multiarm_sca.scene import load_scene

    if args.steps < 100:
        raise UsageError(f"--steps must be at least 100, got {args.steps}")
    model_file = read_model_file(args.model)  # read once: its metadata names the scene
    scene = load_scene(args.scene) if args.scene else scene_of_model(model_file, args.model)
    model = GammaModel(scene, model_file, args.model)  # what load_model does, without re-reading
    results, peers = benchmark_models(
        scene, {model.n_support: model}, args.steps, args.peer_repeats, args.precision
    )
    print(
        f"model {args.model} ({model.n_support} SVs, arms {model.arms[0]}-{model.arms[1]}; "
        f"controller in {args.precision})"
    )
    print(machine_note())
    print()
    print(format_report(scene, results, peers, model.n_support))
    if args.json:
        write_json(args.json, {"results": results, "peers": peers})
    return 0
