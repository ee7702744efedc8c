"""The exception base class of the project (defined in ``scene``, the bottom layer), and the
errors of the command line.

Exit status of ``multiarm-sca``: 2 for a :class:`UsageError` (and argparse's own errors), 1
for every other :class:`MultiarmScaError` (the work failed: unknown scene, missing or corrupt
file, infeasible settings, ...) and for a :class:`MissingExtraError`.
"""

from multiarm_sca.scene.errors import MultiarmScaError, SceneError


class UsageError(MultiarmScaError, ValueError):
    """The command line is wrong: an option value outside its range or options that do not go
    together. Found before any work is done; the CLI exits with status 2."""


class MissingExtraError(MultiarmScaError):
    """A command needs packages of an optional extra that is not installed (exit status 1).

    Attributes:
        extra: the extra's name (``pip install 'multiarm-sca[extra]'``).
        missing: distribution names of the extra that are not installed.
    """

    def __init__(self, command: str, extra: str, missing: list[str]):
        self.extra = extra
        self.missing = list(missing)
        super().__init__(
            f"'{command}' needs the [{extra}] extra (missing: {', '.join(missing)}); "
            f"install it with: pip install 'multiarm-sca[{extra}]'"
        )


__all__ = ["MissingExtraError", "MultiarmScaError", "SceneError", "UsageError"]
