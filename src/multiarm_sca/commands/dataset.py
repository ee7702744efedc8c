"""``multiarm-sca dataset``: generate labelled configuration datasets and inspect them."""

from __future__ import annotations

import argparse
import logging

from multiarm_sca.commands.arguments import (
    arm_pair,
    closed_fraction,
    count,
    positive_float,
    positive_int,
    seed,
)

GENERATE_HELP = """\
Sample joint configurations of a scene, label them collided/free with exact mesh collision
checks (Pinocchio + coal, broad phase), and write them chunk by chunk to a zarr dataset
directory (arrays q, label and optionally features). Chunk k depends only on (seed, k): the
same seed gives the same dataset whatever --workers or --scheduler, and --resume finishes an
interrupted run with exactly the data an uninterrupted one gives.

samplers:
  uniform   i.i.d. uniform within the joint limits
  balanced  rejection sampling to a collided fraction --ratio (default 0.5); reports the base
            collision rate it saw
  boundary  pairs (free, collided) bisected to within --tol rad of the boundary, both kept
  near-surface  boundary points (bisected to --tol) perturbed by --sigma rad in joint space,
            --per-point draws each, both sides kept (for clearance labels near contact)

--clearance also stores the exact signed clearance [m] (minimum mesh distance over the checked
pairs, minus the convex-hull penetration depth in contact, clipped at --clearance-cap).
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="generate and inspect labelled configuration datasets")
    dsub = p.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)
    g = dsub.add_parser(
        "generate",
        help="sample, label and store configurations",
        description=GENERATE_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g.add_argument(
        "--scene", default="panda-pair", help="built-in name or TOML (default %(default)s)"
    )
    g.add_argument(
        "--sampler",
        default="uniform",
        choices=("uniform", "balanced", "boundary", "near-surface"),
        help="sampling strategy (default %(default)s)",
    )
    g.add_argument("--n", type=count, required=True, help="number of configurations (> 0)")
    g.add_argument(
        "--out", required=True, help="dataset directory to create (e.g. datasets/u.zarr)"
    )
    g.add_argument("--seed", type=seed, default=0, help="random seed (default %(default)s)")
    g.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="local worker processes (default: number of CPUs; 1 = this process)",
    )
    g.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="labeller threads per worker (default %(default)s)",
    )
    g.add_argument("--resume", action="store_true", help="continue an interrupted dataset at --out")
    g.add_argument(
        "--features", action="store_true", help="also store the key-point features phi(q)"
    )
    g.add_argument(
        "--ratio",
        type=closed_fraction,
        default=0.5,
        help="balanced: fraction of collided rows (default %(default)s)",
    )
    g.add_argument(
        "--tol",
        type=positive_float,
        default=1e-3,
        help="boundary: joint-space tolerance, Euclidean norm [rad] (default %(default)s)",
    )
    g.add_argument(
        "--sigma",
        type=positive_float,
        default=0.05,
        help="near-surface: perturbation scale per joint [rad] (default %(default)s)",
    )
    g.add_argument(
        "--per-point",
        type=positive_int,
        default=4,
        help="near-surface: draws around each boundary point (default %(default)s)",
    )
    g.add_argument(
        "--clearance",
        action="store_true",
        help="also store the exact signed clearance [m] (array 'clearance')",
    )
    g.add_argument(
        "--clearance-cap",
        type=positive_float,
        default=None,
        help="clip the clearance above this distance [m] (default 0.2; needs --clearance)",
    )
    g.add_argument(
        "--chunk-size",
        type=positive_int,
        default=None,
        help="rows per chunk, the unit of work and of resuming (default: about n/16, a multiple "
        "of 1000 between 1000 and 50000)",
    )
    g.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run the chunks on the Dask cluster at ADDRESS (e.g. tcp://host:8786)",
    )
    g.add_argument(
        "--pair",
        metavar="A,B",
        type=arm_pair,
        default=None,
        help="label only the collision pairs between arms A and B (names or indices)",
    )
    g.set_defaults(func=_generate)
    info = dsub.add_parser(
        "info",
        help="print size, label balance, scene, sampler, seed and progress of a dataset",
        description="Summarise a dataset directory (also an incomplete one).",
    )
    info.add_argument("path", help="dataset directory")
    info.set_defaults(func=_info)
    verify = dsub.add_parser(
        "verify",
        help="check every chunk of a dataset against its checksum",
        description="Read every finished chunk of every array and compare it with the checksum "
        "written with it. Exit status 0 if all are intact; otherwise each missing, unreadable "
        "or damaged chunk is listed, and `dataset generate ... --resume` remakes them.",
    )
    verify.add_argument("path", help="dataset directory")
    verify.set_defaults(func=_verify)


def _generate(args: argparse.Namespace) -> int:
    from multiarm_sca.commands.arguments import usage
    from multiarm_sca.outputs import check_new_dir
    from multiarm_sca.sampling import generate_dataset, make_sampler
    from multiarm_sca.scene import load_scene

    if args.clearance_cap is not None and not args.clearance:
        usage("--clearance-cap needs --clearance")
    check_new_dir(args.out, "--out")
    settings = {
        "balanced": {"ratio": args.ratio},
        "boundary": {"tol": args.tol},
        "near-surface": {"sigma": args.sigma, "per_point": args.per_point, "tol": args.tol},
    }
    sampler = make_sampler(args.sampler, **settings.get(args.sampler, {}))
    scene = load_scene(args.scene)
    ds = generate_dataset(
        scene,
        sampler,
        args.n,
        args.out,
        seed=args.seed,
        workers=args.workers,
        resume=args.resume,
        scheduler=args.scheduler,
        chunk_size=args.chunk_size,
        features=args.features,
        arm_pair=args.pair,
        n_threads=args.threads,
        progress=logging.getLogger("multiarm_sca").isEnabledFor(logging.INFO),
        clearance=args.clearance,
        clearance_cap=args.clearance_cap,
    )
    print(ds.summary())
    return 0


def _info(args: argparse.Namespace) -> int:
    from multiarm_sca.sampling import open_dataset

    print(open_dataset(args.path, allow_incomplete=True).summary())
    return 0


def _verify(args: argparse.Namespace) -> int:
    from multiarm_sca.sampling import DatasetError, open_dataset
    from multiarm_sca.sampling.store import REMAKE_HINT

    ds = open_dataset(args.path, allow_incomplete=True)
    problems = ds.verify()
    checked = len(ds.checked_chunks)
    if problems:
        for p in problems:
            print(p)
        bad = len({p.chunk for p in problems})
        raise DatasetError(
            ds.path, f"{bad} of {checked} chunk(s) missing or damaged; {REMAKE_HINT}"
        )
    state = "complete" if ds.complete else "incomplete"
    print(f"dataset {ds.path}: {checked} chunk(s) intact ({state})")
    return 0
