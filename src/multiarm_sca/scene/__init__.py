"""Scenes: arms from URDF, placements, active joints, collision pairs, key-point features φ(q)
and their Jacobian, and the scene fingerprint. Imports nothing else of the project."""

from __future__ import annotations

import functools
from importlib import resources as _res
from pathlib import Path

from multiarm_sca.scene.build import Arm
from multiarm_sca.scene.errors import JointVectorError, MultiarmScaError, SceneError
from multiarm_sca.scene.joints import LIMIT_TOL, JointLimits
from multiarm_sca.scene.kinematics import Kinematics
from multiarm_sca.scene.scene import Scene
from multiarm_sca.scene.spec import SceneSpec, read_scene_file, spec_from_dict

__all__ = [
    "LIMIT_TOL",
    "Arm",
    "JointLimits",
    "JointVectorError",
    "Kinematics",
    "MultiarmScaError",
    "Scene",
    "SceneError",
    "SceneSpec",
    "builtin_scenes",
    "load_scene",
    "spec_from_dict",
]


def builtin_scenes() -> list[str]:
    """Names of the scenes shipped with the package."""
    folder = _res.files("multiarm_sca.scene") / "scenes"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


@functools.lru_cache(maxsize=16)
def _load_cached(key: str) -> Scene:
    path = Path(key)
    if key in builtin_scenes():
        folder = _res.files("multiarm_sca.scene") / "scenes"
        path = Path(str(folder / f"{key}.toml"))
    elif not path.suffix == ".toml" and not path.exists():
        raise SceneError(
            f"unknown scene '{key}': not a built-in ({', '.join(builtin_scenes())}) "
            "nor a path to a scene TOML file"
        )
    return Scene(read_scene_file(path))


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a built-in scene by name (``panda-pair``, ``baxter``, ``panda-trio``) or a scene
    TOML file by path. Scenes are cached by name/absolute path; do not mutate them."""
    key = str(name_or_path)
    if key not in builtin_scenes():
        key = str(Path(key).resolve()) if Path(key).exists() else key
    return _load_cached(key)
