"""``multiarm-sca train``: fit a budgeted sparse SVM Γ on a dataset, calibrate and export it."""

from __future__ import annotations

import argparse
import logging

from multiarm_sca.commands.arguments import (
    arm_pair,
    at_least,
    fraction,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    usage,
)

#: fewest rows a model is trained on (--max-points, and the dataset): the calibration and
#: held-out splits then hold a few rows each
MIN_ROWS = 100
#: default margin [m] of the clearance calibration
CLEARANCE_MARGIN = 0.01
#: bytes of a model file per basis vector and input (float64), to check the free space of
#: --out before the fit
MODEL_BYTES_PER_BASIS = 8 * 80

DESCRIPTION = """\
Train the boundary function Γ(q) = 1 + h(ψ(φ(q))) − offset of one arm pair: a budgeted RBF SVM
on the standardised model input ψ (all rows, streamed through float32 kernel blocks; at most
--budget basis vectors), then a conservative calibration offset chosen on a held-out split so
that at most --calibrate-target of its collided configurations are called free, then metrics
on another held-out split, then export to a model file (format v4, read by the runtime's
load_model).

Input ψ (--input): 'proximities' is exp(−d/λ) of the distance d between every key point of
one arm and every key point of the other (λ = --proximity-length, 0.1 m; panda-pair: 36
values): 1 at contact, about 0 for far pairs, so that the kernel resolves the centimetres
around contact that decide a label. 'points+distances' is the pair's key points followed by
those distances (36 + 36 = 72 values), 'points' the key points alone (36 values). 'auto'
(default) trains the first two on the same rows (at most 200 000 of them) and keeps the one
whose calibrated model has the better balanced accuracy on the held-out rows; which one wins
depends on the arms (Baxter's long links: the proximities; the Panda's joint origins: the
points and distances). On larger sets the chosen input is then trained on all rows.

Splits: --calibration-fraction and --test-fraction of the rows are held out; the rest trains.

--kind clearance trains the learned clearance d̂(q) [m] instead (a dataset made with
`dataset generate --clearance`, best with --sampler near-surface): per pair of bodies of the
two arms, the support gap of their convex hulls (a lower bound of their distance, searched
over cones of directions) plus a ridge-regressed RBF residual in the pose of one body in the
frame of the other; d̂ is their minimum. --budget is then the total number of basis
functions, split over the body pairs by how often each is near contact (--preset
quick|paper|smoke takes the budget of that pipeline preset: 1000, 3000, 100). The
calibration map sends the raw level at which at most --calibrate-target of the held-out
calibration configurations are in contact to --margin [m], and moves the values near it
only.
"""


#: the names of :data:`multiarm_sca.learning.data.INPUTS` (not imported by ``--help``)
INPUTS = ("proximities", "points+distances", "points")
#: :data:`multiarm_sca.scene.distances.DEFAULT_PROXIMITY_LENGTH` [m] (tests check they agree)
PROXIMITY_LENGTH = 0.1
#: ``--input auto``: the better of :data:`multiarm_sca.learning.workflow.AUTO_INPUTS`
AUTO = "auto"


def add_input_argument(p: argparse.ArgumentParser) -> None:
    """``--input proximities|points+distances|points`` and ``--proximity-length`` (the model
    input ψ; also used by the benchmarks). The names are
    :data:`multiarm_sca.learning.data.INPUTS`, repeated here so that ``--help`` does not import
    the learning layer (tests check that the two agree)."""
    p.add_argument(
        "--input",
        choices=(AUTO, *INPUTS),
        default=AUTO,
        help="model input: 'auto' (default) trains 'proximities' and 'points+distances' and "
        "keeps the better on held-out rows; 'proximities' exp(-d/λ) of the inter-arm "
        "key-point distances; the key points and those distances; the key points only",
    )
    p.add_argument(
        "--proximity-length",
        type=positive_float,
        default=PROXIMITY_LENGTH,
        metavar="λ",
        help=f"λ [m] of --input proximities (default {PROXIMITY_LENGTH})",
    )


def generation_command(attrs: dict) -> str:
    """The ``multiarm-sca dataset generate`` command line that makes the dataset with these
    attributes (same scene, sampler and settings, n, seed, chunk size, pair, features): the
    same rows, since chunk k depends only on the seed and k."""
    import shlex

    argv = ["multiarm-sca", "dataset", "generate", "--scene", str(attrs.get("scene"))]
    argv += ["--sampler", str(attrs.get("sampler")), "--n", str(attrs.get("n"))]
    argv += ["--seed", str(attrs.get("seed")), "--chunk-size", str(attrs.get("chunk_size"))]
    settings = attrs.get("sampler_settings") or {}
    for key in ("ratio", "tol"):
        if key in settings:
            argv += [f"--{key}", repr(settings[key])]
    pair = attrs.get("arm_pair")
    if pair:
        argv += ["--pair", ",".join(str(a) for a in pair)]
    if attrs.get("features"):
        argv.append("--features")
    return shlex.join(argv) + " --out DATASET"


def provenance(args: argparse.Namespace, attrs: dict) -> dict:
    """What made a model, for its metadata: this ``train`` command line and the command, seed
    and sampler of its dataset."""
    import shlex

    argv = getattr(args, "argv", None)
    return {
        "command": shlex.join(["multiarm-sca", *argv]) if argv is not None else None,
        "dataset_command": generation_command(attrs),
        "dataset_n": attrs.get("n"),
        "dataset_fingerprint": attrs.get("scene_fingerprint"),
    }


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train, calibrate and export a budgeted sparse SVM Γ model",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--kind",
        choices=("gamma", "clearance"),
        default="gamma",
        help="model kind: boundary Γ (default) or learned clearance d̂",
    )
    p.add_argument(
        "--preset",
        choices=("quick", "paper", "smoke"),
        help="clearance: take --budget from this pipeline preset",
    )
    p.add_argument(
        "--margin",
        type=non_negative_float,
        default=None,
        help=f"clearance: margin [m] of the calibration, below the dataset's clearance cap "
        f"(default {CLEARANCE_MARGIN})",
    )
    p.add_argument("--dataset", required=True, help="training dataset directory (zarr)")
    p.add_argument("--out", required=True, help="model file to write (e.g. models/m.npz)")
    p.add_argument("--scene", help="scene name or TOML (default: the dataset's scene)")
    p.add_argument(
        "--pair",
        type=arm_pair,
        help="arm pair 'a,b' (names or indices); needed "
        "for scenes with more than two arms (dataset labels must be for that pair)",
    )
    p.add_argument(
        "--budget", type=positive_int, default=3000, help="max basis vectors (default 3000)"
    )
    add_input_argument(p)
    p.add_argument(
        "--gamma",
        type=positive_float,
        help="RBF γ in the standardised input space (default 2.16/n_inputs: 0.06 for 36 "
        "inputs, 0.03 for 72; or the search's best)",
    )
    p.add_argument(
        "--C",
        type=positive_float,
        dest="C",
        help="squared-hinge weight (default 10, or the search's best)",
    )
    p.add_argument(
        "--search",
        action="store_true",
        help="grid-search γ and C on a 20k/20k subsample first (parallel)",
    )
    p.add_argument(
        "--calibrate-target",
        type=fraction,
        default=0.001,
        help="max missed-collision rate on the calibration split (default 0.001)",
    )
    p.add_argument("--no-calibration", action="store_true", help="export with offset 0")
    p.add_argument(
        "--max-points",
        type=at_least(MIN_ROWS),
        help=f"use only the first N rows of the dataset (N >= {MIN_ROWS})",
    )
    p.add_argument(
        "--calibration-fraction",
        type=fraction,
        default=0.05,
        help="rows held out for calibration (default 0.05)",
    )
    p.add_argument(
        "--test-fraction",
        type=fraction,
        default=0.02,
        help="rows held out for the closing metrics (default 0.02)",
    )
    p.add_argument("--jobs", type=positive_int, default=2, help="threads/processes (default 2)")
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of splits, subsample, draws"
    )
    p.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:
    from multiarm_sca.files import check_free_space
    from multiarm_sca.learning.data import DataRequest, load_pair_data
    from multiarm_sca.learning.metrics import format_metrics_table
    from multiarm_sca.learning.workflow import (
        AUTO_INPUTS,
        choose_input,
        export_outcome,
        train_pair_model,
    )
    from multiarm_sca.outputs import check_output_file
    from multiarm_sca.progress import verbosity

    if args.kind != "clearance" and (args.preset or args.margin is not None):
        usage("--preset and --margin are options of --kind clearance (the Γ model has neither)")
    # before the data are read and the model fitted: the folder is writable and has room
    check_output_file(args.out, "--out")
    check_free_space(args.out, args.budget * MODEL_BYTES_PER_BASIS, "the model")
    if args.kind == "clearance":
        return _train_clearance(args)
    auto = args.input == AUTO
    request = DataRequest(
        pair=args.pair,
        max_points=args.max_points,
        columns=INPUTS[1] if auto else args.input,
        proximity_length=args.proximity_length,
        n_jobs=args.jobs,
    )
    data = load_pair_data(args.dataset, args.scene, request)
    _check_rows(args.dataset, data.X.shape[0])
    n_col = int((data.y < 0).sum())
    print(
        f"dataset {args.dataset}: {data.X.shape[0]} rows ({n_col} collided), "
        f"{data.X.shape[1]} inputs ({args.input}), arms {data.arms[0]}-{data.arms[1]}, "
        f"scene {data.scene.name}"
    )
    target = None if args.no_calibration else args.calibrate_target
    settings = dict(
        budget=args.budget,
        gamma=args.gamma,
        C=args.C,
        search=args.search,
        calibrate_target=target,
        calibration_fraction=args.calibration_fraction,
        test_fraction=args.test_fraction,
        n_jobs=args.jobs,
        seed=args.seed,
        verbose=verbosity(),
    )
    meta = provenance(args, data.attrs)
    o = None
    if auto:
        print(f"--input auto: {' and '.join(AUTO_INPUTS)} on the same rows")
        choice = choose_input(data, args.proximity_length, log=print, **settings)
        print(f"chosen input: {choice.name}")
        data = choice.data
        meta["input_choice"] = {"scores": choice.scores, "chosen": choice.name}
        if choice.outcome is not None:
            o = choice.outcome
            export_outcome(o, data, args.out, meta)
    if o is None:
        o = train_pair_model(data, out=args.out, metadata=meta, **settings)
    est = o.estimator
    if o.search is not None:
        print("\nsearch (validation accuracy, best first):")
        for r in o.search.results:
            print(
                f"  gamma {r['gamma']:<7g} C {r['C']:<7g} accuracy {r['accuracy']:.4f}  "
                f"missed {r['missed_collision_rate']:.4f}  false alarm "
                f"{r['false_alarm_rate']:.4f}  ({r['fit_s']:.1f} s)"
            )
    print(
        f"\nmodel {o.path}: {est.n_basis_} basis vectors (budget {args.budget}), "
        f"gamma {est.gamma_:g}, C {est.C:g}, fit {o.fit_seconds:.1f} s on {o.n_train} rows "
        f"(total {o.seconds:.1f} s), training accuracy {est.train_accuracy_:.4f}"
    )
    if o.calibration is not None:
        _report_calibration(o, args.calibration_fraction)
    if o.held_out:
        print(f"\nheld-out split ({o.n_test} rows):")
        print(format_metrics_table({f"held-out {k}": m for k, m in o.held_out.items()}))
    return 0


def _report_calibration(o, fraction: float) -> None:
    """The calibration line, and a warning when the calibration split has too few collided
    rows to measure the target (:func:`multiarm_sca.learning.calibration.support_message`)."""
    from multiarm_sca.learning.calibration import support_message

    c = o.calibration
    short = "" if c.supported else ", too few to measure the target"
    print(
        f"calibration on {o.n_calibration} rows ({c.n_collided} collided of {c.rows_needed} "
        f"needed{short}): offset {c.offset:.4g} for target {c.target:g}: missed "
        f"{c.before['missed_collision_rate']:.5f} -> {c.after['missed_collision_rate']:.5f}, "
        f"false alarm {c.before['false_alarm_rate']:.5f} -> {c.after['false_alarm_rate']:.5f}"
    )
    warning = support_message(c, o.n_train + o.n_calibration + o.n_test, fraction)
    if warning:  # on stderr, also with --quiet
        logging.getLogger("multiarm_sca").warning(warning)


def _train_clearance(args: argparse.Namespace) -> int:
    from multiarm_sca.commands.pipeline import PRESETS
    from multiarm_sca.learning.clearance import train_clearance_model
    from multiarm_sca.progress import detail_enabled
    from multiarm_sca.scene.bodies import body_pairs, scene_bodies

    budget = PRESETS[args.preset].budget if args.preset else args.budget
    margin = CLEARANCE_MARGIN if args.margin is None else args.margin
    from multiarm_sca.sampling import open_dataset
    from multiarm_sca.scene import load_scene

    ds = open_dataset(args.dataset)
    cap = ds.attrs.get("clearance_cap")
    if cap is not None and not margin < float(cap):
        usage(
            f"--margin {margin:g} m must be below the dataset's clearance cap {float(cap):g} m "
            "(clearances above the cap are not stored)"
        )
    _check_rows(args.dataset, min(ds.n, args.max_points or ds.n))
    scene_arg = args.scene or _dataset_scene(args.dataset, ds.attrs)
    scene = load_scene(scene_arg)
    if args.pair:
        a, b = (scene.arm_index(x) for x in args.pair)
        if a == b:
            usage(f"--pair {','.join(map(str, args.pair))} names arm '{scene.arms[a].name}' twice")
    arms = tuple(str(scene.arms[scene.arm_index(a)].name) for a in args.pair) if args.pair else None
    a, b = sorted(scene.arm_index(x) for x in (arms or (0, 1)))
    n_pairs = len(body_pairs(scene, scene_bodies(scene), (a, b)))
    n_basis = max(1, budget // n_pairs)
    fit, path = train_clearance_model(
        args.dataset,
        args.out,
        scene_name=scene_arg,
        arms=arms,  # type: ignore[arg-type]
        n_basis=n_basis,
        max_points=args.max_points,
        calibration_fraction=max(args.calibration_fraction, 0.05),
        calibrate_target=None if args.no_calibration else args.calibrate_target,
        margin=margin,
        gamma=args.gamma or 0.08,
        n_jobs=args.jobs,
        seed=args.seed,
        verbose=detail_enabled(),
    )
    mf = fit.model_file
    c = fit.calibration
    print(
        f"clearance model {path}: {mf.n_pairs} body pairs, "
        f"{int((mf.weights[:, : mf.n_basis] != 0).sum())} basis functions (budget {budget}, "
        f"at most {mf.n_basis} per pair), {mf.n_parameters} stored parameters, "
        f"{fit.n_rows} pair rows; "
        f"targets {fit.target_seconds:.1f} s, fit {fit.fit_seconds:.1f} s"
    )
    b0, b1 = c["before"], c["after"]
    print(
        f"calibration: offset {c['offset_m'] * 1e3:.2f} mm at margin {margin * 1e3:.1f} mm: "
        f"missed_at_margin {b0['missed_at_margin']:.5f} -> {b1['missed_at_margin']:.5f}; near "
        f"MAE {b0['near_clearance_mae_mm']:.2f} mm, p99 {b0['near_clearance_p99_mm']:.2f} mm "
        "(before the offset)"
    )
    return 0


def _check_rows(dataset: str, rows: int) -> None:
    """Refuse to train on fewer than :data:`MIN_ROWS` rows (the splits would be empty)."""
    from multiarm_sca.learning.errors import TrainingDataError

    if rows < MIN_ROWS:
        raise TrainingDataError(
            f"dataset {dataset}: {rows} rows, and a model needs at least {MIN_ROWS} (training, "
            "calibration and held-out rows)"
        )


def _dataset_scene(path: str, attrs: dict) -> str:
    """The scene of a dataset, for ``--scene`` left out: a built-in by name, or the scene
    file it was made from while that file exists; otherwise an error that asks for --scene."""
    from pathlib import Path

    from multiarm_sca.scene import SceneError, builtin_scenes

    name = str(attrs.get("scene"))
    if name in builtin_scenes():
        return name
    source = str((attrs.get("scene_record") or {}).get("source") or "")
    if source and Path(source).is_file():
        return source
    made_from = f"the scene file {source}" if source else "a scene file"
    raise SceneError(
        f"dataset {path} was made from {made_from} (scene '{name}'), not a built-in scene: pass "
        "--scene PATH to that scene TOML"
    )
