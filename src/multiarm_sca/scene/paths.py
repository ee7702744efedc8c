"""Where robot descriptions come from.

Paths in scene files may start with ``erd:`` (relative to the ``robots/`` folder of the
installed ``example-robot-data`` package, e.g. ``erd:panda_description/urdf/panda.urdf``) or
``package://<package>/...`` as in ROS URDFs (``example-robot-data``, then the folders of
``ROS_PACKAGE_PATH`` and the ``share/`` folders of ``AMENT_PREFIX_PATH``, then the folders
above the referencing file); ``file://`` URIs and other paths are taken relative to the
referencing file (the scene file, or the URDF for its meshes). No network access: everything
comes from installed packages.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

from multiarm_sca.scene.errors import SceneError

ERD_PREFIX = "erd:"
PACKAGE_PREFIX = "package://"
FILE_PREFIX = "file://"
#: how deep below a ``ROS_PACKAGE_PATH`` entry a package folder is looked for
_ROS_SEARCH_DEPTH = 3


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
        "cannot find the example-robot-data package (robots/ folder), which the built-in "
        "scenes and erd: paths need; it comes with the [robots] extra: "
        "pip install 'multiarm-sca[robots]' (or set MULTIARM_SCA_ERD_SHARE)"
    )


def ros_package_folder(package: str) -> Path | None:
    """The folder of ROS package ``package`` from ``ROS_PACKAGE_PATH`` (an entry named like the
    package, ``<entry>/<package>``, or a folder of that name holding a ``package.xml`` at most
    three levels below an entry) or ``AMENT_PREFIX_PATH`` (``<prefix>/share/<package>``);
    None if neither has it."""
    for entry in filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)):
        root = Path(entry)
        if root.name == package and root.is_dir():
            return root
        if (root / package).is_dir():
            return root / package
        for depth in range(1, _ROS_SEARCH_DEPTH + 1):
            for manifest in root.glob("/".join(["*"] * depth) + "/package.xml"):
                if manifest.parent.name == package:
                    return manifest.parent
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        folder = Path(prefix) / "share" / package
        if folder.is_dir():
            return folder
    return None


def resolve_path(path: str, base_dir: Path | None) -> Path:
    """Resolve ``erd:``, ``package://``, ``file://`` and relative paths to an absolute path
    (its existence is not checked).

    Raises:
        SceneError: a ``package://`` package is found nowhere (the message names the places
            searched).
    """
    if path.startswith(ERD_PREFIX):
        return (
            example_robot_data_share() / "example-robot-data" / "robots" / path[len(ERD_PREFIX) :]
        )
    if path.startswith(PACKAGE_PREFIX):
        rest = path[len(PACKAGE_PREFIX) :]
        package, _, sub = rest.partition("/")
        if package == "example-robot-data":
            return example_robot_data_share() / "example-robot-data" / sub
        folder = ros_package_folder(package)
        if folder is not None:
            return folder / sub
        if base_dir is not None:
            # a package next to the URDF's package folder: <pkg_root>/<package>/<sub>
            for parent in [base_dir, *base_dir.parents]:
                if parent.name == package:
                    return parent / sub
                if (parent / package).is_dir():
                    return parent / package / sub
        raise SceneError(
            f"cannot resolve package {package!r} of {path!r}: not in ROS_PACKAGE_PATH, "
            "AMENT_PREFIX_PATH nor above the referencing file"
        )
    if path.startswith(FILE_PREFIX):
        path = path[len(FILE_PREFIX) :]
    p = Path(path)
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    return p
