"""The scene fingerprint: a hex SHA-256 that changes whenever anything a dataset or model
depends on changes (URDF and mesh contents, placements, active joints, fixed values, checked
pairs, geometry options)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import pinocchio as pin

from multiarm_sca.scene.build import Arm
from multiarm_sca.scene.spec import SceneSpec

FINGERPRINT_VERSION = 1


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def scene_fingerprint(
    spec: SceneSpec,
    meshes: dict[str, list[Path]],
    arms: Sequence[Arm],
    fixed_values: dict[str, float],
    geom_model: pin.GeometryModel,
    pairs: Sequence[tuple[int, int]],
    urdf_hashes: dict[str, str] | None = None,
) -> str:
    """The fingerprint of a built scene (see the module docstring); ``urdf_hashes`` gives the
    SHA-256 of each robot's URDF (of its expansion for ``.xacro``; default: of the file)."""
    hashes = urdf_hashes or {}
    robots = [
        {
            "name": r.name,
            "urdf": hashes.get(r.name) or _sha256_file(r.urdf),
            "meshes": sorted(_sha256_file(p) for p in meshes[r.name]),
            "xyz": [round(v, 12) for v in r.xyz],
            "rpy": [round(v, 12) for v in r.rpy],
        }
        for r in spec.robots
    ]
    gm = geom_model.geometryObjects
    doc = {
        "version": FINGERPRINT_VERSION,
        "robots": robots,
        "arms": [{"name": a.name, "robot": a.robot, "joints": list(a.joints)} for a in arms],
        "fixed": {k: round(v, 12) for k, v in sorted(fixed_values.items())},
        "pairs": [[gm[i].name, gm[j].name] for i, j in pairs],
        "geometry": {
            "mode": spec.geometry.mode,
            "inflation": spec.geometry.inflation,
            "intra_arm": spec.geometry.intra_arm,
        },
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
