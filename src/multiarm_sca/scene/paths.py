"""Where robot descriptions come from.

Paths in scene files may start with ``erd:`` (relative to the ``robots/`` folder of the
installed ``example-robot-data`` package, e.g. ``erd:panda_description/urdf/panda.urdf``) or
``package://example-robot-data/...`` as in the shipped URDFs; other relative paths are taken
relative to the scene file. No network access: everything comes from installed packages.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

from multiarm_sca.scene.errors import SceneError

ERD_PREFIX = "erd:"
PACKAGE_PREFIX = "package://"


@functools.lru_cache(maxsize=1)
def example_robot_data_share() -> Path:
    """The ``share`` folder that holds ``example-robot-data/robots``.

    ``MULTIARM_SCA_ERD_SHARE`` overrides the search (a folder containing ``example-robot-data``).
    """
    env = os.environ.get("MULTIARM_SCA_ERD_SHARE")
    candidates: list[Path] = []
    if env:
        candidates.append(Path(env))
    for entry in sys.path:
        if entry:
            candidates.append(Path(entry) / "cmeel.prefix" / "share")
    candidates.append(Path(sys.prefix) / "share")
    candidates.append(Path("/opt/openrobots/share"))
    for cand in candidates:
        if (cand / "example-robot-data" / "robots").is_dir():
            return cand.resolve()
    raise SceneError(
        "cannot find the example-robot-data package (robots/ folder); install it with "
        "`pip install example-robot-data` or set MULTIARM_SCA_ERD_SHARE"
    )


def resolve_path(path: str, base_dir: Path | None) -> Path:
    """Resolve ``erd:``, ``package://`` and relative paths to an absolute path (not checked)."""
    if path.startswith(ERD_PREFIX):
        return (
            example_robot_data_share() / "example-robot-data" / "robots" / path[len(ERD_PREFIX) :]
        )
    if path.startswith(PACKAGE_PREFIX):
        rest = path[len(PACKAGE_PREFIX) :]
        package, _, sub = rest.partition("/")
        if package == "example-robot-data":
            return example_robot_data_share() / "example-robot-data" / sub
        if base_dir is not None:
            # a package next to the URDF's package folder: <pkg_root>/<package>/<sub>
            for parent in [base_dir, *base_dir.parents]:
                if parent.name == package:
                    return parent / sub
                if (parent / package).is_dir():
                    return parent / package / sub
        raise SceneError(f"cannot resolve mesh package '{package}' in {path}")
    p = Path(path)
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    return p
