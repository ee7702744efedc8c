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
    home = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]  # optional; one value per joint
    acceleration = { panda_joint2 = 5.0 }           # optional [rad/s²]: a number, a list or
    jerk = 2000.0                                   # a table per joint [rad/s³] (motion_limits)

Arms appear in the order given; the active joint vector q is the concatenation of their joints.
An arm's ``home`` [rad or m] is its part of :attr:`Scene.home` (default: the middle of each
joint range); it is not part of the scene's fingerprint.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Sequence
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
    # the arm's home configuration [rad or m], one value per joint (None: mid-range)
    home: tuple[float, ...] | None = None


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


#: the keys each table of a scene file may hold, and what each holds (said when a key is
#: unknown). To add a key: an entry here, and its reading in :func:`spec_from_dict`.
SCHEMA: dict[str, dict[str, str]] = {
    "scene": {
        "name": "string",
        "geometry": "table",
        "robots": "array of tables",
        "arms": "array of tables",
    },
    "geometry": {
        "mode": '"mesh" or "convex"',
        "inflation": "number [m]",
        "intra_arm": "true or false",
    },
    "robots": {
        "name": "string",
        "urdf": "path",
        "srdf": "path",
        "xyz": "3 numbers [m]",
        "rpy": "3 numbers [rad]",
        "fixed": "table: joint name = number [rad or m]",
        "xacro_args": "table: argument = value",
    },
    "arms": {
        "name": "string",
        "robot": "string",
        "joints": "array of joint names",
        "task_frame": "frame name",
        "feature_frames": "array of frame names",
        "base_frame": "frame name",
        "acceleration": "joint acceleration limits [rad/s²]: a number, a list or a table",
        "jerk": "joint jerk limits [rad/s³]: a number, a list or a table",
        "home": "one number per joint [rad or m]",
    },
}

#: largest |coordinate| [m] of a robot's base: a scene is a workcell, not a map
MAX_BASE_DISTANCE = 1e3
#: largest |angle| [rad] of a robot's rpy (one turn either way; degrees are a mistake)
MAX_RPY = 2.0 * math.pi + 1e-9
#: largest geometry inflation [m] (more makes every pair of links collide)
MAX_INFLATION = 1.0


def _finite_number(value: Any) -> bool:
    """An int or float (not a bool) that is finite."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _table(value: Any, kind: str, what: str) -> dict:
    """``value`` if it is a table holding only keys of ``SCHEMA[kind]``; an unknown key is
    refused with the nearest known one."""
    if not isinstance(value, dict):
        raise SceneError(f"{what} must be a table, got {type(value).__name__}")
    allowed = SCHEMA[kind]
    for key in value:
        if key not in allowed:
            near = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.6)
            hint = f"did you mean '{near[0]}'? " if near else ""
            raise SceneError(
                f"{what}: unknown key {key!r} ({hint}keys of [{kind}]: {', '.join(allowed)})"
            )
    return value


def _vec3(value: Any, what: str, bound: float, unit: str) -> tuple[float, float, float]:
    if value is None:
        return (0.0, 0.0, 0.0)
    if (
        not isinstance(value, list | tuple)
        or len(value) != 3
        or not all(_finite_number(v) for v in value)
    ):
        raise SceneError(f"{what} must be a list of 3 finite numbers [{unit}], got {value!r}")
    if any(abs(v) > bound for v in value):
        raise SceneError(
            f"{what} must lie within ±{bound:g} [{unit}] in each coordinate, got {value!r}"
        )
    return (float(value[0]), float(value[1]), float(value[2]))


def _require(table: dict, key: str, what: str, kind: type | tuple[type, ...] = str):
    if key not in table:
        raise SceneError(f"{what}: missing key '{key}'")
    value = table[key]
    if not isinstance(value, kind):
        raise SceneError(f"{what}: '{key}' has the wrong type ({type(value).__name__})")
    return value


def _optional_string(table: dict, key: str, what: str) -> str | None:
    value = table.get(key)
    if value is not None and (not isinstance(value, str) or not value):
        raise SceneError(f"{what}: '{key}' must be a non-empty string, got {value!r}")
    return value


def _names(value: Any, key: str, what: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise SceneError(f"{what}: '{key}' must be a non-empty list of names, got {value!r}")
    return tuple(value)


def _joint_values(value: Any, joints: Sequence[str], what: str) -> tuple[tuple[str, float], ...]:
    """An arm's ``acceleration`` / ``jerk`` key as (joint, value) pairs (validated)."""
    from multiarm_sca.scene.motion_limits import joint_overrides

    return () if value is None else tuple(joint_overrides(value, joints, what).items())


def _home(value: Any, joints: Sequence[str], what: str) -> tuple[float, ...] | None:
    """An arm's ``home`` key: one finite number per joint (its range is checked by the scene)."""
    if value is None:
        return None
    if not isinstance(value, list | tuple) or not all(_finite_number(v) for v in value):
        raise SceneError(f"{what}: 'home' must be a list of finite numbers, got {value!r}")
    if len(value) != len(joints):
        raise SceneError(
            f"{what}: 'home' has {len(value)} values, the arm has {len(joints)} joints"
        )
    return tuple(float(v) for v in value)


def spec_from_dict(data: dict, base_dir: Path | None, source: str) -> SceneSpec:
    """Validate a parsed scene table (see the module docstring and :data:`SCHEMA`).

    Raises:
        SceneError: naming ``source``, the table and the key: an unknown key (with the
            nearest known one), a missing one, a value of the wrong type or out of range.
    """
    from multiarm_sca.scene.paths import resolve_path

    data = _table(data, "scene", source or "scene")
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
        r = _table(r, "robots", what)
        rname = _require(r, "name", what)
        if not rname or "/" in rname:
            raise SceneError(f"{what}: 'name' must be non-empty and without '/', got {rname!r}")
        urdf = resolve_path(_require(r, "urdf", what), base_dir)
        srdf_name = _optional_string(r, "srdf", what)
        srdf = resolve_path(srdf_name, base_dir) if srdf_name else None
        fixed = r.get("fixed", {})
        if not isinstance(fixed, dict):
            raise SceneError(f"{what}: 'fixed' must map joint names to numbers")
        for jname, v in fixed.items():
            if not _finite_number(v):
                raise SceneError(
                    f"{what}: fixed value of joint {jname!r} must be a finite number, got {v!r}"
                )
        xacro_args = r.get("xacro_args", {})
        if not isinstance(xacro_args, dict) or not all(
            isinstance(v, str | bool) or _finite_number(v) for v in xacro_args.values()
        ):
            raise SceneError(f"{what}: 'xacro_args' must map argument names to values")
        robots.append(
            RobotSpec(
                name=rname,
                urdf=urdf,
                srdf=srdf,
                xyz=_vec3(r.get("xyz"), f"{what}.xyz", MAX_BASE_DISTANCE, "m"),
                rpy=_vec3(r.get("rpy"), f"{what}.rpy", MAX_RPY, "rad"),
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
        a = _table(a, "arms", what)
        aname = _require(a, "name", what)
        if not aname or "/" in aname:
            raise SceneError(f"{what}: 'name' must be non-empty and without '/', got {aname!r}")
        robot = a.get("robot", aname if len(robots) > 1 else robots[0].name)
        if not isinstance(robot, str) or robot not in names:
            raise SceneError(
                f"{what}: unknown robot {robot!r} (robots: {', '.join(map(repr, names))})"
            )
        joints = _names(_require(a, "joints", what, list), "joints", what)
        ff = a.get("feature_frames")
        arms.append(
            ArmSpec(
                name=aname,
                robot=robot,
                joints=joints,
                task_frame=_require(a, "task_frame", what),
                feature_frames=None
                if ff is None or ff == []
                else _names(ff, "feature_frames", what),
                base_frame=_optional_string(a, "base_frame", what),
                acceleration=_joint_values(a.get("acceleration"), joints, f"{what}.acceleration"),
                jerk=_joint_values(a.get("jerk"), joints, f"{what}.jerk"),
                home=_home(a.get("home"), joints, what),
            )
        )
    anames = [a.name for a in arms]
    if len(set(anames)) != len(anames):
        raise SceneError(f"{source}: arm names must be unique, got {anames}")
    g = _table(data.get("geometry", {}), "geometry", f"{source}: geometry")
    mode = g.get("mode", "mesh")
    if not isinstance(mode, str) or mode not in ("mesh", "convex"):
        raise SceneError(f"{source}: geometry.mode must be 'mesh' or 'convex', got {mode!r}")
    inflation = g.get("inflation", 0.0)
    if not _finite_number(inflation) or not 0 <= inflation <= MAX_INFLATION:
        raise SceneError(
            f"{source}: geometry.inflation must be a finite number >= 0 [m] (at most "
            f"{MAX_INFLATION:g}), got {inflation!r}"
        )
    intra_arm = g.get("intra_arm", False)
    if not isinstance(intra_arm, bool):
        raise SceneError(f"{source}: geometry.intra_arm must be true or false, got {intra_arm!r}")
    geometry = GeometryOptions(mode=mode, inflation=float(inflation), intra_arm=intra_arm)
    return SceneSpec(
        name=name, robots=tuple(robots), arms=tuple(arms), geometry=geometry, source=source
    )


def read_scene_file(path: Path) -> SceneSpec:
    """The spec of a scene file.

    Raises:
        SceneError: the file is missing or unreadable, not UTF-8 text, not TOML, or not a
            scene (:func:`spec_from_dict`).
    """
    if not path.is_file():
        raise SceneError(f"scene file not found: {path}")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SceneError(f"cannot read scene file {path}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(
            f"scene file {path} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
            f"{exc.start})"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(
            f"invalid TOML in scene file {path}: {' '.join(str(exc).split())}"
        ) from None
    return spec_from_dict(data, path.parent.resolve(), str(path))
