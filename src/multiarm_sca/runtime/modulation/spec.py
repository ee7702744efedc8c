"""Obstacles from plain data (a TOML table, a JSON object), for scenario files.

    {"type": "sphere", "center": [0.5, 0.0, 0.4], "radius": 0.1}
    {"type": "box", "center": [...], "half_sizes": [...], "power": 4, "orientation": [[...]]}
    {"type": "ellipsoid", "center": [...], "axes": [...]}
    {"type": "superellipsoid", "center": [...], "axes": [...], "power": 2}

``power`` only for box and superellipsoid. Optional keys of every type: ``margin``,
``reactivity``, ``repulsion``, ``boundary``, ``orientation`` (rotation matrix, or an angle [rad]
in 2-D), ``velocity``, ``angular_velocity`` (a constant twist from the given pose at t = 0
becomes a :class:`.ConstantTwist` motion).
Lengths in metres, velocities in m/s and rad/s.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from multiarm_sca.runtime.modulation.errors import ObstacleSpecError
from multiarm_sca.runtime.modulation.motion import ConstantTwist
from multiarm_sca.runtime.modulation.obstacle import Obstacle
from multiarm_sca.runtime.modulation.superellipsoid import (
    Cuboid,
    Ellipsoid,
    Sphere,
    SuperEllipsoid,
)

#: type -> (class, required keys, keys of its own besides the common ones)
_SHAPES: dict[str, tuple[type[SuperEllipsoid], tuple[str, ...], tuple[str, ...]]] = {
    "sphere": (Sphere, ("radius",), ()),
    "ellipsoid": (Ellipsoid, ("axes",), ()),
    "box": (Cuboid, ("half_sizes",), ("power",)),
    "cuboid": (Cuboid, ("half_sizes",), ("power",)),
    "superellipsoid": (SuperEllipsoid, ("axes",), ("power",)),
}
_OPTIONAL = ("margin", "reactivity", "repulsion", "boundary", "orientation")


def build_obstacle(spec: Mapping[str, Any]) -> Obstacle:
    """One obstacle from a mapping (see the module doc).

    Raises:
        ObstacleSpecError: unknown type, missing or unknown key, or an invalid value.
    """
    kind = str(spec.get("type", "")).lower()
    if kind not in _SHAPES:
        raise ObstacleSpecError("type", spec.get("type"), f"choose one of {sorted(_SHAPES)}")
    cls, required, own = _SHAPES[kind]
    optional = (*_OPTIONAL, *own)
    allowed = {"type", "center", *required, *optional, "velocity", "angular_velocity"}
    unknown = sorted(set(spec) - allowed)
    if unknown:
        raise ObstacleSpecError(kind, unknown, f"unknown keys; allowed: {sorted(allowed)}")
    missing = [k for k in ("center", *required) if k not in spec]
    if missing:
        raise ObstacleSpecError(kind, missing, "missing keys")
    kwargs = {k: spec[k] for k in optional if k in spec}
    if "velocity" in spec or "angular_velocity" in spec:
        kwargs["motion"] = ConstantTwist(
            spec["center"],
            spec.get("velocity"),
            spec.get("orientation"),
            spec.get("angular_velocity"),
        )
    return cls(spec["center"], *(spec[k] for k in required), **kwargs)
