"""The geometry pairs a scene checks: every pair of geometries of two different arms, and, on
request, the pairs within one arm that its SRDF does not disable."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.spec import SceneSpec
from multiarm_sca.scene.urdf import SEP, srdf_disabled_pairs


def make_convex(geom_model: pin.GeometryModel) -> None:
    """Replace every mesh of ``geom_model`` by its convex hull (in place)."""
    for g in geom_model.geometryObjects:
        geo = g.geometry
        if hasattr(geo, "buildConvexHull"):
            geo.buildConvexHull(True, "Qt")
            g.geometry = geo.convex


def geometry_owners(
    spec: SceneSpec, model: pin.Model, geom_model: pin.GeometryModel, joint_arm: np.ndarray
) -> np.ndarray:
    """(n_geom,) the arm each geometry moves with; a body fixed to a robot of a single arm
    belongs to that arm, a body shared by several arms of one robot gets −1."""
    arms_of_robot: dict[str, list[int]] = {}
    for a, arm in enumerate(spec.arms):
        arms_of_robot.setdefault(arm.robot, []).append(a)
    owner = []
    for g in geom_model.geometryObjects:
        a = joint_arm[g.parentJoint]
        if a < 0:
            candidates = arms_of_robot.get(g.name.split(SEP, 1)[0], [])
            a = candidates[0] if len(candidates) == 1 else -1
        owner.append(int(a))
    return np.asarray(owner)


def checked_pairs(
    spec: SceneSpec, model: pin.Model, geom_model: pin.GeometryModel, owner: np.ndarray
) -> list[tuple[int, int]]:
    """Geometry index pairs ``(i, j)``, i < j, to check: between different arms, and within an
    arm (``geometry.intra_arm``) for bodies on different joints not disabled by the SRDF.

    Raises:
        SceneError: there is no pair at all.
    """
    disabled: set[frozenset[str]] = set()
    if spec.geometry.intra_arm:
        for robot in spec.robots:
            if robot.srdf is not None:
                disabled |= srdf_disabled_pairs(robot.srdf, robot.name)
    objects = geom_model.geometryObjects
    link = [model.frames[g.parentFrame].name for g in objects]
    pairs: list[tuple[int, int]] = []
    ngeom = len(owner)
    for gi in range(ngeom):
        for gj in range(gi + 1, ngeom):
            oi, oj = owner[gi], owner[gj]
            if oi >= 0 and oj >= 0 and oi != oj:
                pairs.append((gi, gj))
            elif spec.geometry.intra_arm and (oi >= 0 or oj >= 0):
                if objects[gi].parentJoint == objects[gj].parentJoint:
                    continue
                if frozenset((link[gi], link[gj])) in disabled:
                    continue
                pairs.append((gi, gj))
    if not pairs:
        raise SceneError(f"scene '{spec.name}': no collision pairs between arms")
    return pairs


def pairs_of_arm_pairs(
    pairs: list[tuple[int, int]], owner: np.ndarray, n_arms: int
) -> dict[tuple[int, int], np.ndarray]:
    """For each arm pair (a, b), a < b: the indices into ``pairs`` of its geometry pairs."""
    out = {}
    for a in range(n_arms):
        for b in range(a + 1, n_arms):
            idx = [k for k, (gi, gj) in enumerate(pairs) if {owner[gi], owner[gj]} == {a, b}]
            out[(a, b)] = np.asarray(idx, dtype=np.intp)
    return out
