"""Scene description: robots placed in the world, arms as joint subsets, geometry options.

A scene file is TOML::

    name = "panda-pair"

    [geometry]            # optional
    mode = "mesh"         # "mesh" (exact, as shipped) or "convex" (convex hulls)
    inflation = 0.0       # [m] added to every collision geometry's security margin
    intra_arm = false     # also check pairs inside one arm / arm-body, filtered by the SRDF

    [[robots]]
    name = "left"                                   # prefix of its links and joints
    urdf = "erd:panda_description/urdf/panda.urdf"  # erd:, package:// or a path
    srdf = "erd:panda_description/srdf/panda.srdf"  # optional, for intra-arm filtering
    xyz = [0.0, 0.0, 0.0]                           # [m] base placement in the world
    rpy = [0.0, 0.0, 0.0]                           # [rad] roll pitch yaw
    fixed = { panda_finger_joint1 = 0.0 }           # values of inactive joints (default 0)
    xacro_args = { arm_id = "fr3" }                 # optional; arguments of a .xacro file

    [[arms]]
    name = "left"
    robot = "left"
    joints = ["panda_joint1", ...]                  # active joints, in scene order
    task_frame = "panda_hand_tcp"
    feature_frames = ["panda_link3", ...]           # optional; key points of φ(q)
    base_frame = "panda_link0"                      # optional; default the robot's root link
    acceleration = { panda_joint2 = 5.0 }           # optional [rad/s²]: a number, a list or
    jerk = 2000.0                                   # a table per joint [rad/s³] (motion_limits)

Arms appear in the order given; the active joint vector q is the concatenation of their joints.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from multiarm_sca.scene.errors import SceneError


@dataclass(frozen=True)
class RobotSpec:
    name: str
    urdf: Path
    srdf: Path | None = None
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fixed: dict[str, float] = field(default_factory=dict)
    xacro_args: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ArmSpec:
    name: str
    robot: str
    joints: tuple[str, ...]
    task_frame: str
    feature_frames: tuple[str, ...] | None = None
    base_frame: str | None = None
    # (joint, limit) pairs of the scene file's acceleration [rad/s²] and jerk [rad/s³] keys
    acceleration: tuple[tuple[str, float], ...] = ()
    jerk: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class GeometryOptions:
    mode: str = "mesh"
    inflation: float = 0.0
    intra_arm: bool = False


@dataclass(frozen=True)
class SceneSpec:
    name: str
    robots: tuple[RobotSpec, ...]
    arms: tuple[ArmSpec, ...]
    geometry: GeometryOptions = GeometryOptions()
    source: str = ""


def _finite_number(value: Any) -> bool:
    """An int or float (not a bool) that is finite."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _vec3(value: Any, what: str) -> tuple[float, float, float]:
    if value is None:
        return (0.0, 0.0, 0.0)
    if (
        not isinstance(value, list | tuple)
        or len(value) != 3
        or not all(_finite_number(v) for v in value)
    ):
        raise SceneError(f"{what} must be a list of 3 finite numbers, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _require(table: dict, key: str, what: str, kind: type | tuple[type, ...] = str):
    if key not in table:
        raise SceneError(f"{what}: missing key '{key}'")
    value = table[key]
    if not isinstance(value, kind):
        raise SceneError(f"{what}: '{key}' has the wrong type ({type(value).__name__})")
    return value


def _joint_values(value: Any, joints: list, what: str) -> tuple[tuple[str, float], ...]:
    """An arm's ``acceleration`` / ``jerk`` key as (joint, value) pairs (validated)."""
    from multiarm_sca.scene.motion_limits import joint_overrides

    return () if value is None else tuple(joint_overrides(value, joints, what).items())


def spec_from_dict(data: dict, base_dir: Path | None, source: str) -> SceneSpec:
    """Validate a parsed scene table (see the module docstring for the schema)."""
    from multiarm_sca.scene.paths import resolve_path

    name = data.get("name", Path(source).stem if source else "scene")
    if not isinstance(name, str) or not name:
        raise SceneError(f"{source}: 'name' must be a non-empty string")
    robots_raw = data.get("robots")
    arms_raw = data.get("arms")
    if not isinstance(robots_raw, list) or not robots_raw:
        raise SceneError(f"{source}: needs at least one [[robots]] table")
    if not isinstance(arms_raw, list) or len(arms_raw) < 2:
        raise SceneError(f"{source}: needs at least two [[arms]] tables")
    robots = []
    for i, r in enumerate(robots_raw):
        what = f"{source}: robots[{i}]"
        if not isinstance(r, dict):
            raise SceneError(f"{what} must be a table")
        rname = _require(r, "name", what)
        if not rname or "/" in rname:
            raise SceneError(f"{what}: 'name' must be non-empty and without '/', got {rname!r}")
        urdf = resolve_path(_require(r, "urdf", what), base_dir)
        srdf = resolve_path(r["srdf"], base_dir) if r.get("srdf") else None
        fixed = r.get("fixed", {})
        if not isinstance(fixed, dict):
            raise SceneError(f"{what}: 'fixed' must map joint names to numbers")
        for jname, v in fixed.items():
            if not _finite_number(v):
                raise SceneError(
                    f"{what}: fixed value of joint '{jname}' must be a finite number, got {v!r}"
                )
        xacro_args = r.get("xacro_args", {})
        if not isinstance(xacro_args, dict) or not all(
            isinstance(v, str | int | float | bool) for v in xacro_args.values()
        ):
            raise SceneError(f"{what}: 'xacro_args' must map argument names to values")
        robots.append(
            RobotSpec(
                name=rname,
                urdf=urdf,
                srdf=srdf,
                xyz=_vec3(r.get("xyz"), f"{what}.xyz"),
                rpy=_vec3(r.get("rpy"), f"{what}.rpy"),
                fixed={k: float(v) for k, v in fixed.items()},
                xacro_args={
                    k: (str(v).lower() if isinstance(v, bool) else str(v))
                    for k, v in xacro_args.items()
                },
            )
        )
    names = [r.name for r in robots]
    if len(set(names)) != len(names):
        raise SceneError(f"{source}: robot names must be unique, got {names}")
    arms = []
    for i, a in enumerate(arms_raw):
        what = f"{source}: arms[{i}]"
        if not isinstance(a, dict):
            raise SceneError(f"{what} must be a table")
        aname = _require(a, "name", what)
        if not aname or "/" in aname:
            raise SceneError(f"{what}: 'name' must be non-empty and without '/', got {aname!r}")
        robot = a.get("robot", aname if len(robots) > 1 else robots[0].name)
        if robot not in names:
            raise SceneError(f"{what}: unknown robot '{robot}' (robots: {', '.join(names)})")
        joints = _require(a, "joints", what, list)
        if not joints or not all(isinstance(j, str) for j in joints):
            raise SceneError(f"{what}: 'joints' must be a non-empty list of joint names")
        ff = a.get("feature_frames")
        if ff is not None and (not isinstance(ff, list) or not all(isinstance(f, str) for f in ff)):
            raise SceneError(f"{what}: 'feature_frames' must be a list of frame names")
        arms.append(
            ArmSpec(
                name=aname,
                robot=robot,
                joints=tuple(joints),
                task_frame=_require(a, "task_frame", what),
                feature_frames=tuple(ff) if ff else None,
                base_frame=a.get("base_frame"),
                acceleration=_joint_values(a.get("acceleration"), joints, f"{what}.acceleration"),
                jerk=_joint_values(a.get("jerk"), joints, f"{what}.jerk"),
            )
        )
    anames = [a.name for a in arms]
    if len(set(anames)) != len(anames):
        raise SceneError(f"{source}: arm names must be unique, got {anames}")
    g = data.get("geometry", {})
    mode = g.get("mode", "mesh")
    if mode not in ("mesh", "convex"):
        raise SceneError(f"{source}: geometry.mode must be 'mesh' or 'convex', got {mode!r}")
    inflation = g.get("inflation", 0.0)
    if not _finite_number(inflation) or inflation < 0:
        raise SceneError(
            f"{source}: geometry.inflation must be a finite number >= 0 [m], got {inflation!r}"
        )
    geometry = GeometryOptions(
        mode=mode, inflation=float(inflation), intra_arm=bool(g.get("intra_arm", False))
    )
    return SceneSpec(
        name=name, robots=tuple(robots), arms=tuple(arms), geometry=geometry, source=source
    )


def read_scene_file(path: Path) -> SceneSpec:
    if not path.is_file():
        raise SceneError(f"scene file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"invalid TOML in scene file {path}: {exc}") from None
    return spec_from_dict(data, path.parent.resolve(), str(path))
