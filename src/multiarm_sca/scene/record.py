"""A scene's record: what a dataset or model file keeps so that the scene it was made for is
found again without ``--scene`` (the scene file's path and its resolved spec), and refused
clearly if it changed since.

A built-in scene is found by its name; a scene from a TOML file by its path, or, if that file
is gone, rebuilt from the resolved spec (absolute URDF paths, placements, arms, options). Either
way the scene's fingerprint must equal the recorded one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.scene import Scene
from multiarm_sca.scene.spec import SceneSpec, read_scene_file, spec_from_dict

RECORD_VERSION = 1


def spec_to_dict(spec: SceneSpec) -> dict[str, Any]:
    """The spec as a JSON-able table that :func:`~multiarm_sca.scene.spec.spec_from_dict`
    reads back into an equal spec (paths absolute)."""
    robots = []
    for r in spec.robots:
        robot: dict[str, Any] = {
            "name": r.name,
            "urdf": str(r.urdf.resolve()),
            "xyz": list(r.xyz),
            "rpy": list(r.rpy),
            "fixed": dict(r.fixed),
        }
        if r.srdf is not None:
            robot["srdf"] = str(r.srdf.resolve())
        if r.xacro_args:
            robot["xacro_args"] = dict(r.xacro_args)
        robots.append(robot)
    arms = []
    for a in spec.arms:
        arm: dict[str, Any] = {
            "name": a.name,
            "robot": a.robot,
            "joints": list(a.joints),
            "task_frame": a.task_frame,
        }
        if a.feature_frames:
            arm["feature_frames"] = list(a.feature_frames)
        if a.base_frame:
            arm["base_frame"] = a.base_frame
        for key in ("acceleration", "jerk"):
            if getattr(a, key):
                arm[key] = dict(getattr(a, key))
        if a.home is not None:
            arm["home"] = list(a.home)
        arms.append(arm)
    g = spec.geometry
    return {
        "name": spec.name,
        "geometry": {"mode": g.mode, "inflation": g.inflation, "intra_arm": g.intra_arm},
        "robots": robots,
        "arms": arms,
    }


def scene_record(scene: Scene) -> dict[str, Any]:
    """What a dataset or model keeps of its scene: name, fingerprint, source file and spec."""
    source = scene.spec.source
    return {
        "version": RECORD_VERSION,
        "name": scene.name,
        "fingerprint": scene.fingerprint,
        "source": str(Path(source).resolve()) if source else "",
        "spec": spec_to_dict(scene.spec),
    }


def scene_from_record(
    name: str | None, record: dict[str, Any] | None, fingerprint: str | None, what: str
) -> Scene:
    """The scene a dataset or model (``what``, for messages) was made for.

    Args:
        name: the scene name it stores (a built-in is loaded by name).
        record: its :func:`scene_record`, if any.
        fingerprint: the fingerprint it stores (None: not checked here).

    Raises:
        SceneError: the scene cannot be found, or it changed since (fingerprint differs).
    """
    from multiarm_sca.scene import builtin_scenes, load_scene

    def checked(scene: Scene, where: str) -> Scene:
        if fingerprint and scene.fingerprint != fingerprint:
            raise SceneError(
                f"{what} was made for scene '{name}' ({fingerprint[:12]}), but {where} now "
                f"builds {scene.fingerprint[:12]}: a URDF, mesh, placement or option changed; "
                "regenerate it or pass --scene"
            )
        return scene

    if not record:
        if not name:
            raise SceneError(f"{what} does not name its scene; pass --scene")
        return checked(load_scene(name), f"scene '{name}'")
    source = str(record.get("source") or "")
    if name in builtin_scenes():
        scene = load_scene(name)
        if not fingerprint or scene.fingerprint == fingerprint:
            return scene
    if source and Path(source).is_file():
        # read afresh, not from load_scene's cache: the file may have been edited since
        return checked(Scene(read_scene_file(Path(source))), f"its scene file {source}")
    spec_table = record.get("spec")
    if not isinstance(spec_table, dict):
        raise SceneError(f"{what}: its scene file {source or '?'} is gone and no spec is stored")
    spec = spec_from_dict(spec_table, None, source or f"{what} (recorded scene)")
    return checked(Scene(spec), f"its recorded scene (file {source or '?'} is gone)")
