"""``multiarm-sca simulate``: closed-loop episodes with exact ground-truth collision checks."""

from __future__ import annotations

import argparse

from multiarm_sca.commands.arguments import (
    keep_records,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    usage,
)

DESCRIPTION = """\
Run closed-loop episodes: a linear task-space DS per hand (gain 3/s, speed cap 0.3 m/s) feeds
the self-collision QP controller at the control period; q is integrated (explicit Euler, clipped
to the joint limits) and checked against the exact meshes after every step (minimum inter-arm
distance every --clearance-every steps). Scenarios: swap, same-point, cross, random, moving,
obstacle (a sphere between the hands, DS modulated around it); 'all' = the adversarial four
(swap, same-point, cross, moving). Prints collision rate, goal-reached rate (all arms within
2 cm), final distance, stalls (> 5 cm away with mean |qdot| < 0.05 rad/s over the last 0.5 s),
minimum clearance and step latency, per scenario and mode.

Scenario close-work: pose targets (position and orientation of every hand) taken from a
collision-free goal configuration whose exact clearance is 8-30 mm; reached = every hand within
1 cm and 5 deg of its target pose (the success to read is the reached rate with SCA among the
episodes reached without it: use --compare).

Controller: without --model, the exact near field (clearance rows -grad(d).qdot <= k(d - m) of
the convex-hull pairs below the activation distance, margin m = --margin); this is the default,
as it keeps the true clearance at the margin and reaches close-work goals. Each --model adds its
Gamma rows (the classifier, which keeps Gamma >= 2, centimetres from contact); --near-field adds
the near field to them.

--physics mujoco: the same episodes in MuJoCo (the scene's URDFs, 1 kHz physics, each joint a
gravity-compensated position servo on the integrated command within the URDF effort limits);
the controller runs at --control-rate, sees q with --noise rad of encoder noise, and its command
reaches the servo --latency control ticks later. Contacts are counted by the exact check on the
true q (collided) and by MuJoCo (arm-arm contacts of the convex hulls)."""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="closed-loop episodes with ground-truth collision checks",
        description=DESCRIPTION,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--scene",
        default=None,
        help="built-in scene name or TOML path (default: the first model's scene, else panda-pair)",
    )
    p.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="M",
        help="Γ model file or shipped model name (panda-pair, baxter, panda-trio-a-b, ...), "
        "one per arm pair (repeat the option)",
    )
    p.add_argument(
        "--scenario",
        default="all",
        help="swap|same-point|cross|random|moving|obstacle, a comma list, 'all' (adversarial "
        "four) or 'every'",
    )
    p.add_argument("--episodes", type=positive_int, default=100, help="episodes per scenario")
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="first seed (seeds seed..seed+N-1)"
    )
    p.add_argument(
        "--safety",
        default=None,
        metavar="NAME",
        help="the collision rows by name: near-field (the default without --model: exact "
        "distances near contact), classifier (the --model Γ rows), mix (both); "
        "multiarm_sca.runtime.safety",
    )
    p.add_argument(
        "--near-field",
        action="store_true",
        help="with --model: also the exact near field (it is the default without --model)",
    )
    p.add_argument(
        "--margin",
        type=non_negative_float,
        default=0.01,
        help="clearance margin m [m] of the near-field and clearance rows",
    )
    p.add_argument(
        "--activation",
        type=positive_float,
        default=None,
        help="near-field activation distance [m] (default 0.1; must exceed margin + 5 mm)",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--no-sca", action="store_true", help="only the same QP without collision constraints"
    )
    mode.add_argument(
        "--compare", action="store_true", help="run every episode with and without the constraint"
    )
    p.add_argument("--duration", type=positive_float, default=4.0, help="episode time limit [s]")
    p.add_argument("--dt", type=positive_float, default=0.002, help="control period [s]")
    p.add_argument(
        "--clearance-every", type=positive_int, default=25, help="exact clearance period [steps]"
    )
    p.add_argument(
        "--physics",
        choices=("none", "mujoco"),
        default="none",
        help="integrate q kinematically (none) or simulate the arms in MuJoCo",
    )
    p.add_argument(
        "--latency",
        type=non_negative_int,
        default=None,
        metavar="TICKS",
        help="with --physics mujoco: command delay [control ticks] (default 1)",
    )
    p.add_argument(
        "--noise",
        type=non_negative_float,
        default=None,
        metavar="RAD",
        help="with --physics mujoco: encoder noise, standard deviation [rad] (default 0)",
    )
    p.add_argument(
        "--control-rate",
        type=positive_float,
        default=None,
        metavar="HZ",
        help="controller rate [Hz] (default 1/--dt); with --physics it must divide 1000 Hz",
    )
    p.add_argument("--jobs", type=positive_int, default=2, help="worker processes")
    p.add_argument("--plot", metavar="DIR", help="write PNGs of the first episode per scenario")
    p.add_argument("--export", metavar="DIR", help="write the kept trajectories as npz")
    p.add_argument("--csv", action="store_true", help="with --export, also write CSV files")
    p.add_argument(
        "--keep",
        type=keep_records,
        default=1,
        help="records kept for --plot/--export: first K seeds, 'all', or 'collided'",
    )
    p.add_argument("--json", metavar="PATH", help="write the metrics table as JSON (- for stdout)")
    p.add_argument("--markdown", action="store_true", help="print the table as markdown")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from multiarm_sca.commands.common import check_extras, write_json
    from multiarm_sca.errors import UsageError
    from multiarm_sca.outputs import check_output_dir, check_output_file
    from multiarm_sca.scene import Scene
    from multiarm_sca.sim.errors import SimulationError
    from multiarm_sca.sim.metrics import close_work_success, format_table, metrics_table
    from multiarm_sca.sim.runner import RunSettings, export_records, run_episodes
    from multiarm_sca.sim.scenarios import explicit_names, undrawable_scenarios

    names = _check_options(args)
    if args.json and args.json != "-":
        check_output_file(args.json, "--json")
    for option, folder in (("--plot", args.plot), ("--export", args.export)):
        if folder:
            check_output_dir(folder, option)
    if args.near_field and not args.model:
        raise UsageError("--near-field adds the near field to --model; without --model it is on")
    models = [_check_model_file(m) for m in args.model]
    scene = args.scene
    if scene is None and models:
        from multiarm_sca.runtime.model_file import read_model_file, scene_of_model

        scene = scene_of_model(read_model_file(models[0]), models[0])
    modes = (True, False) if args.compare else ((False,) if args.no_sca else (True,))
    dt = args.dt if args.control_rate is None else 1.0 / args.control_rate
    physics = None
    if args.physics == "mujoco":
        check_extras("multiarm-sca simulate --physics mujoco", ["physics"])
        from multiarm_sca.sim.physics import PhysicsSettings

        physics = PhysicsSettings(
            latency=1 if args.latency is None else args.latency,
            noise=args.noise or 0.0,
        )
        physics.substeps(dt)
    elif args.latency is not None or args.noise is not None:
        raise UsageError("--latency and --noise belong to --physics mujoco")
    settings = RunSettings(
        scene=scene or "panda-pair",
        models=tuple(models),
        near_field=args.near_field or not args.model,
        near_field_options={} if args.activation is None else {"activation": args.activation},
        controller_options={"margin": args.margin},
        dt=dt,
        duration=args.duration,
        clearance_every=args.clearance_every,
        physics=physics,
    )
    if args.plot:
        check_extras("multiarm-sca simulate --plot", ["viz"])
    keep = args.keep
    implied = [n for n in names if n not in explicit_names(args.scenario)]
    if implied:  # 'all' / 'every': leave out the scenarios this scene cannot set up
        from multiarm_sca.scene import load_scene

        sc = settings.scene if isinstance(settings.scene, Scene) else load_scene(settings.scene)
        left = undrawable_scenarios(sc, implied, args.seed, args.duration)
        for name, reason in left.items():
            print(f"note: {reason}: '{name}' left out of '{args.scenario}' for this scene")
        names = [n for n in names if n not in left]
        if not names:
            raise SimulationError(f"no scenario of '{args.scenario}' can be drawn on this scene")
    summaries, records = run_episodes(
        settings,
        names,
        args.episodes,
        seed=args.seed,
        modes=modes,
        n_jobs=args.jobs,
        keep=keep,
    )
    rows = metrics_table(summaries)
    print(format_table(rows, markdown=args.markdown))
    success = close_work_success(summaries)
    if success is not None:
        hit, base = success
        print(
            f"close-work success: {hit} of the {base} episodes reached without the constraint "
            f"are reached with it ({100 * hit / max(base, 1):.1f} %)"
        )
    for r in rows:
        if r["sca"] and r["collisions"] and r["scenario"] != "all":
            print(f"collided with SCA: {r['scenario']} seeds {r['collided_seeds']}")
    if args.plot:
        from multiarm_sca.sim.plots import plot_records

        for path in plot_records(records, Path(args.plot)):
            print(f"plot {path}")
    if args.export:
        paths = export_records(records, Path(args.export), csv=args.csv)
        print(f"exported {len(paths)} files to {args.export}")
    if args.json:
        write_json(args.json, rows)
    return 0


def _check_options(args) -> list[str]:
    """The usage errors of options that depend on each other (exit status 2, before any
    work); returns the scenario names."""
    from multiarm_sca.runtime.controller import ACTIVATION_BUFFER
    from multiarm_sca.runtime.nearfield import ACTIVATION
    from multiarm_sca.runtime.settings import ControllerSettings
    from multiarm_sca.sim.errors import ScenarioError
    from multiarm_sca.sim.scenarios import scenario_names

    try:
        names = scenario_names(args.scenario)
    except ScenarioError as exc:
        usage(f"--scenario: {exc}")
    if args.safety is not None:
        _apply_safety(args)
    k = ControllerSettings.k
    if args.dt * k >= 1:
        usage(
            f"--dt {args.dt:g}: the control period must be below 1/k = {1 / k:g} s (the "
            f"discrete barrier's gain k = {k:g}/s)"
        )
    if args.dt > args.duration:
        usage(f"--dt {args.dt:g} s is longer than --duration {args.duration:g} s")
    if args.near_field or not args.model:
        activation = ACTIVATION if args.activation is None else args.activation
        if activation < args.margin + ACTIVATION_BUFFER:
            usage(
                f"--activation {activation:g} m must exceed --margin {args.margin:g} m by at "
                f"least {ACTIVATION_BUFFER:g} m (the near field gives rows only below it)"
            )
    elif args.activation is not None:
        usage("--activation sets the near field's distance: it needs --near-field with --model")
    return names


def _apply_safety(args) -> None:
    """``--safety NAME`` as the rows it names (the presets of :mod:`multiarm_sca.runtime.safety`):
    ``classifier`` is ``--model`` alone, ``mix`` ``--model --near-field``, ``near-field`` no
    ``--model``; a contradiction is a usage error."""
    from multiarm_sca.runtime.errors import ControllerError
    from multiarm_sca.runtime.safety import safety_preset

    try:
        preset = safety_preset(args.safety)
    except ControllerError as exc:
        usage(f"--safety: {exc}")
    if args.near_field:
        usage(f"--near-field with --safety {preset.name}: --safety names the rows (mix: both)")
    if preset.gamma and not args.model:
        usage(f"--safety {preset.name} needs --model (a Γ model per arm pair)")
    if args.model and not preset.gamma:
        usage(f"--safety {preset.name} takes no --model (mix adds the models' rows)")
    args.near_field = preset.near_field and preset.gamma


def _check_model_file(path: str) -> str:
    """The file of ``--model path`` (a file or a shipped model's name, resolved by
    :func:`~multiarm_sca.runtime.model_names.resolve_model_path`); neither, or a model of
    another kind than Γ, in one line."""
    from multiarm_sca.runtime.errors import ModelFormatError
    from multiarm_sca.runtime.model_file import file_kind, read_arrays
    from multiarm_sca.runtime.model_names import resolve_model_path
    from multiarm_sca.sim.errors import SimulationError

    try:
        resolved = str(resolve_model_path(path))
    except ModelFormatError as exc:
        raise SimulationError(f"--model {path}: {exc.problem}") from None
    kind = file_kind(read_arrays(resolved), path)
    if kind != "gamma":
        raise SimulationError(
            f"--model {path} is a {kind} model: simulate takes Γ model files (made by "
            "`multiarm-sca train`, --kind gamma)"
        )
    return resolved
