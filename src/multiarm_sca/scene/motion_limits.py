"""Acceleration and jerk limits of the arms' joints, with their sources.

The URDF gives position and velocity limits only. What a real arm's controller also refuses
are commands whose acceleration or jerk exceed its limits (libfranka aborts on them), so the
scene carries, per active joint, an acceleration limit [rad/s² or m/s²] and a jerk limit
[rad/s³ or m/s³]: from the table below by the robot's URDF (its file name), overridden by the
scene file's ``acceleration`` / ``jerk`` keys of an arm (a number for every joint of the arm,
a list with one value per joint, or a table ``{ joint = value }``).

====================  ===========================================  ==========================
robot (URDF)          acceleration [rad/s²], joints 1…n            jerk [rad/s³]
====================  ===========================================  ==========================
Franka Panda          15, 7.5, 10, 12.5, 15, 20, 20                7500, 3750, 5000, 6250,
(``panda.urdf``)      (datasheet, Franka Control Interface docs,   7500, 10000, 10000
                      "Limits for Panda")                          (same page)
UR3/UR5/UR10 and      5.0 every joint (``ur_moveit_config``        default rule: 250
e-series (``ur*``)    ``joint_limits.yaml``: the arm has torque,
                      not acceleration, limits; chosen
                      conservatively there)
Baxter, xArm7,        no published joint acceleration / jerk       default rule
Kinova j2s6s200,      limit found: default rule
Unitree Z1
====================  ===========================================  ==========================

Default rule (no source; conservative, stated): ``a = 2.5·v`` (full speed after 0.4 s at the
limit; the Panda's datasheet allows 3.4–7.7·v) and ``j = 50·a`` (full acceleration after
20 ms; the Panda allows it after 2 ms). Velocity limits are the URDF's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from multiarm_sca.scene.errors import SceneError

#: default rule: acceleration limit = DEFAULT_ACCELERATION_PER_VELOCITY · velocity limit [1/s]
DEFAULT_ACCELERATION_PER_VELOCITY = 2.5
#: default rule: jerk limit = DEFAULT_JERK_PER_ACCELERATION · acceleration limit [1/s]
DEFAULT_JERK_PER_ACCELERATION = 50.0

#: per robot family (matched on the URDF file name): (acceleration, jerk) per joint name
#: (None: the default rule)
_PANDA: dict[str, tuple[float | None, float | None]] = {
    f"panda_joint{i + 1}": (a, j)
    for i, (a, j) in enumerate(
        zip(
            (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
            (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0),
            strict=True,
        )
    )
}
_UR: dict[str, tuple[float | None, float | None]] = {
    name: (5.0, None)
    for name in (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
}
TABLE: dict[str, dict[str, tuple[float | None, float | None]]] = {
    "panda": _PANDA,
    "fr3": {k.replace("panda", "fr3"): v for k, v in _PANDA.items()},
    "ur": _UR,
}


def family(urdf: Path | str) -> str | None:
    """The table entry of a URDF by its file name (``panda.urdf`` → ``panda``, ``ur5_robot``,
    ``ur10e.urdf`` → ``ur``), or None."""
    stem = Path(str(urdf)).name.split(".")[0].lower()
    if stem.startswith("panda"):
        return "panda"
    if stem.startswith("fr3"):
        return "fr3"
    if stem.startswith("ur") and stem[2:3].isdigit():
        return "ur"
    return None


def joint_overrides(value, joints: Sequence[str], what: str) -> dict[str, float]:
    """The per-joint values of a scene file's ``acceleration`` / ``jerk`` key (a number, a
    list with one value per joint, or a table joint → value); raises :class:`SceneError`."""
    if isinstance(value, Mapping):
        out = dict(value)
        unknown = sorted(set(out) - set(joints))
        if unknown:
            raise SceneError(f"{what}: unknown joint(s) {', '.join(unknown)}")
    elif isinstance(value, list | tuple):
        if len(value) != len(joints):
            raise SceneError(
                f"{what}: needs {len(joints)} values (one per joint), got {len(value)}"
            )
        out = dict(zip(joints, value, strict=True))
    else:
        out = dict.fromkeys(joints, value)
    for j, v in out.items():
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        if not ok:
            raise SceneError(
                f"{what}: the limit of joint '{j}' must be a finite number > 0, got {v!r}"
            )
    return {j: float(v) for j, v in out.items()}


def arm_limits(
    urdf: Path | str,
    joints: Sequence[str],
    velocity: np.ndarray,
    acceleration=None,
    jerk=None,
    what: str = "arm",
) -> tuple[np.ndarray, np.ndarray]:
    """(acceleration, jerk) limits (len(joints),) of one arm: the table (by ``urdf``), the
    default rule where it has none, then the scene file's overrides.

    Args:
        urdf: the robot's URDF path (its file name picks the table entry).
        joints: the arm's joint names (unprefixed).
        velocity: (len(joints),) the URDF velocity limits [rad/s or m/s].
        acceleration, jerk: the scene file's values, or None.
    """
    entry = TABLE.get(family(urdf) or "", {})
    v = np.asarray(velocity, dtype=float)
    acc = np.empty(len(joints))
    jer = np.empty(len(joints))
    over_a = joint_overrides(acceleration, joints, f"{what}.acceleration") if acceleration else {}
    over_j = joint_overrides(jerk, joints, f"{what}.jerk") if jerk else {}
    for i, name in enumerate(joints):
        a, j = entry.get(name, (None, None))
        a = over_a.get(name, a if a is not None else DEFAULT_ACCELERATION_PER_VELOCITY * v[i])
        j = over_j.get(name, j if j is not None else DEFAULT_JERK_PER_ACCELERATION * a)
        acc[i], jer[i] = a, j
    if not (np.all(np.isfinite(acc)) and np.all(acc > 0) and np.all(np.isfinite(jer))):
        raise SceneError(f"{what}: acceleration limits need finite velocity limits > 0")
    return acc, jer
