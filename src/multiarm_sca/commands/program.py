"""The ``multiarm-sca`` program: the parser of every command, and the run of one command
(:func:`main`; :mod:`multiarm_sca.cli` is its entry point, and the ``pipeline`` command runs the
other commands through it).

Each command group lives in its own module under :mod:`multiarm_sca.commands` and exposes
``register(subparsers)``; heavy imports happen inside the command functions so that
``multiarm-sca --help`` stays fast and works with the runtime install alone.

Conventions of every command:

- ``-v/--verbose`` and ``-q/--quiet`` (before or after the command name) set the level of the
  ``multiarm_sca`` logger: INFO by default, DEBUG with ``-v``, WARNING with ``-q``. Progress
  bars are shown only while that logger is enabled for INFO. Log records go to standard error;
  results (tables, summaries) go to standard output.
- ``--json -`` writes the JSON to standard output; the human-readable output of that run then
  goes to standard error, so standard output is exactly one JSON document.
- Exit status: 0 success; 2 usage error (argparse's errors and
  :class:`~multiarm_sca.errors.UsageError`: an option value outside its range, options that
  do not go together); 1 the work failed (any other
  :class:`~multiarm_sca.MultiarmScaError`, e.g. a missing or corrupt file, an unknown scene,
  or a command whose optional extra is not installed); 130 interrupted (Ctrl-C); 143 after
  SIGTERM (the command's clean-up runs: e.g. a dataset run that finished no chunk removes its
  directory); 141, silently, when the reader of standard output has gone (``| head``).
- A command whose extra is missing says which one in one line (``pip install
  'multiarm-sca[train]'``); a command module that fails to import is reported on standard
  error and its command exits 1 with the import error, instead of vanishing from the list.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence

from multiarm_sca.errors import UsageError
from multiarm_sca.scene.errors import MultiarmScaError

LOGGER_NAME = "multiarm_sca"
log = logging.getLogger(LOGGER_NAME)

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

#: optional extras each command needs (beyond the runtime install), checked before it runs
COMMAND_EXTRAS: dict[str, tuple[str, ...]] = {
    "scene": (),
    "dataset": ("data",),
    "train": ("train",),
    "evaluate": ("train",),
    "bench": ("bench",),
    "simulate": ("data",),
    "pipeline": ("data", "train", "viz", "bench"),
    "modulation": ("viz",),
    "view": ("data", "viewer"),
}

#: exit status of a usage error (as argparse's own) and of a failure of the work
EXIT_USAGE = 2
EXIT_FAILURE = 1


def _add_verbosity(parser: argparse.ArgumentParser, default) -> None:
    """``-v/--verbose`` and ``-q/--quiet`` (subcommands use ``default=SUPPRESS`` so that a flag
    given before the command name is not reset by the subcommand's default)."""
    if parser.prefix_chars != "-":  # an unavailable command (see _unavailable)
        return
    have = parser._option_string_actions
    if "-v" not in have and "--verbose" not in have:
        parser.add_argument(
            "-v",
            "--verbose",
            action="count",
            default=0 if default is None else default,
            help="more log output (DEBUG level of the multiarm_sca logger)",
        )
    if "-q" not in have and "--quiet" not in have:
        parser.add_argument(
            "-q",
            "--quiet",
            action="store_true",
            default=False if default is None else default,
            help="warnings and errors only (no progress bars)",
        )


def _leaf_parsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield parser
        return
    for action in subs:
        for child in dict.fromkeys(action.choices.values()):  # aliases share a parser
            yield from _leaf_parsers(child)


def _unavailable(sub: argparse._SubParsersAction, name: str, exc: BaseException) -> None:
    """Register ``name`` as a command that reports why its module did not import."""
    reason = f"{type(exc).__name__}: {exc}"
    print(
        f"error: the '{name}' command failed to import ({reason}); it is unavailable",
        file=sys.stderr,
    )
    # no option prefix: every argument after the name is taken as is, and the command reports
    # the import error instead of a usage error
    p = sub.add_parser(name, help=f"(unavailable: {reason})", add_help=False, prefix_chars="\0")
    p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    p.set_defaults(verbose=0, quiet=False)

    def fail(args: argparse.Namespace) -> int:
        raise MultiarmScaError(f"the '{name}' command failed to import: {reason}")

    p.set_defaults(func=fail, command=name)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="multiarm-sca",
        description=(
            "Learned self-collision avoidance for multi-arm robots: generate labelled "
            "configuration datasets, train a sparse SVM boundary function Gamma, evaluate "
            "it, and run the real-time QP controller that uses it."
        ),
        epilog="exit status: 0 success, 1 the work failed, 2 usage error, 130 interrupted, "
        "143 terminated",
    )
    from multiarm_sca import __version__

    parser.add_argument("--version", action="version", version=f"multiarm-sca {__version__}")
    _add_verbosity(parser, None)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"multiarm_sca.commands.{name}")
        except Exception as exc:  # any import failure is reported, never silently dropped
            _unavailable(sub, name, exc)
            continue
        module.register(sub)
    for leaf in _leaf_parsers(parser):
        if leaf is not parser:
            _add_verbosity(leaf, argparse.SUPPRESS)
    return parser


def log_level(verbose: int, quiet: bool) -> int:
    """The ``multiarm_sca`` logger level for ``-v`` (count) and ``-q``; ``-q`` wins."""
    if quiet:
        return logging.WARNING
    return logging.DEBUG if verbose else logging.INFO


class _StderrHandler(logging.StreamHandler):
    """Writes to the *current* ``sys.stderr`` (which tests and redirections replace)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


@contextlib.contextmanager
def _logging(level: int) -> Iterator[None]:
    """Route the ``multiarm_sca`` logger to standard error at ``level`` for one command, then
    restore its previous state (``main`` may run inside another ``main``, as in pipeline)."""
    saved = (log.level, log.propagate)
    handler = None
    if not any(isinstance(h, _StderrHandler) for h in log.handlers):
        handler = _StderrHandler()
        log.addHandler(handler)
    for h in log.handlers:
        if isinstance(h, _StderrHandler):
            fmt = "%(levelname)s %(name)s: %(message)s" if level <= logging.DEBUG else "%(message)s"
            h.setFormatter(logging.Formatter(fmt))
    log.setLevel(level)
    log.propagate = False
    try:
        yield
    finally:
        log.setLevel(saved[0])
        log.propagate = saved[1]
        if handler is not None:
            log.removeHandler(handler)


def _json_target(args: argparse.Namespace) -> str | None:
    for dest in ("json", "json_out"):
        value = getattr(args, dest, None)
        if value is not None:
            return str(value)
    return None


@contextlib.contextmanager
def _json_to_stdout(args: argparse.Namespace) -> Iterator[None]:
    """With ``--json -``, keep the real standard output for the JSON and send everything else
    the command prints to standard error."""
    from multiarm_sca.commands import common

    if _json_target(args) != common.STDOUT:
        yield
        return
    saved = common.json_stream
    common.json_stream = sys.stdout
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        common.json_stream = saved


#: exit status after SIGTERM, and when the reader of standard output has gone (SIGPIPE), as a
#: shell reports a process ended by that signal
EXIT_TERMINATED = 128 + signal.SIGTERM
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE


def _terminate(signum, frame) -> None:
    """SIGTERM ends the command as an exception, so that its clean-up runs (a dataset run
    that finished no chunk removes its directory, temporary files are removed)."""
    raise SystemExit(int(EXIT_TERMINATED))


@contextlib.contextmanager
def _sigterm_unwinds() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _quiet_broken_pipe() -> int:
    """Standard output was closed by its reader (``| head``): stop quietly, as Unix tools do.
    Python would report the failed flush at exit, so standard output is pointed at
    /dev/null first."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return int(EXIT_BROKEN_PIPE)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        with _sigterm_unwinds():
            rc = _main(argv)
            sys.stdout.flush()  # here, not at exit, where a closed pipe cannot be handled
            return rc
    except BrokenPipeError:
        return _quiet_broken_pipe()


def _main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) and usage errors (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        with _logging(log_level(args.verbose, args.quiet)), _json_to_stdout(args):
            from multiarm_sca.commands.common import check_extras

            extras = COMMAND_EXTRAS.get(args.command, ())
            check_extras(f"multiarm-sca {args.command}", extras)
            rc = args.func(args)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except MultiarmScaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)
