"""The ``multiarm-sca`` command.

Each command group lives in its own module under :mod:`multiarm_sca.commands` and exposes
``register(subparsers)``; heavy imports happen inside the command functions so that
``multiarm-sca --help`` stays fast. Any :class:`~multiarm_sca.MultiarmScaError` raised by a
command becomes a one-line ``error: ...`` message and exit status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from multiarm_sca.scene.errors import MultiarmScaError

#: command modules, in the order they appear in ``--help``
COMMAND_MODULES = (
    "scene",
    "dataset",
    "train",
    "evaluate",
    "bench",
    "simulate",
    "pipeline",
    "modulation",
    "view",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="multiarm-sca",
        description=(
            "Learned self-collision avoidance for multi-arm robots: generate labelled "
            "configuration datasets, train a sparse SVM boundary function Gamma, evaluate "
            "it, and run the real-time QP controller that uses it."
        ),
    )
    from multiarm_sca import __version__

    parser.add_argument("--version", action="version", version=f"multiarm-sca {__version__}")
    parser.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress bars (sets the multiarm_sca logger to WARNING)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"multiarm_sca.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"multiarm_sca.commands.{name}":
                continue  # command group not built yet
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    logger = logging.getLogger("multiarm_sca")
    level = logger.level
    if args.quiet:
        logger.setLevel(logging.WARNING)
    elif level == logging.NOTSET:
        logger.setLevel(logging.INFO)  # a nested call (pipeline) keeps its caller's level
    try:
        rc = args.func(args)
    except MultiarmScaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        logger.setLevel(level)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
