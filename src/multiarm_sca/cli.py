"""The ``multiarm-sca`` command: its entry point (``multiarm-sca = multiarm_sca.cli:main``,
``python -m multiarm_sca``).

The program (the parser of every command, the conventions every command follows, the modules
that register the commands) is :mod:`multiarm_sca.commands.program`, beside the commands, so
that a command that runs others (``pipeline``) does not import back up here.
"""

from __future__ import annotations

import sys

from multiarm_sca.commands.program import (
    COMMAND_EXTRAS,
    COMMAND_MODULES,
    EXIT_BROKEN_PIPE,
    EXIT_FAILURE,
    EXIT_TERMINATED,
    EXIT_USAGE,
    LOGGER_NAME,
    _leaf_parsers,
    build_parser,
    log_level,
    main,
)

__all__ = [
    "COMMAND_EXTRAS",
    "COMMAND_MODULES",
    "EXIT_BROKEN_PIPE",
    "EXIT_FAILURE",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "LOGGER_NAME",
    "_leaf_parsers",
    "build_parser",
    "log_level",
    "main",
]

if __name__ == "__main__":
    sys.exit(main())
