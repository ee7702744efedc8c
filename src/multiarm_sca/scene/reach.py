"""Which arm pairs can touch at all: a reach sphere per arm (an upper bound on how far any of
its collision geometry gets from a fixed centre, over every joint value), and the pairs whose
spheres overlap. A pair whose spheres are apart can never collide, so it needs no model.

The centre is the origin of the arm's first active joint, which does not move (every joint
that no arm lists is locked). The radius follows the chain by the triangle inequality: the
distance from the centre to a point of a geometry attached to joint k is at most the sum of
the distances between successive joint origins up to k plus the farthest corner of the
geometry's bounding box from joint k's origin; a geometry that does not move with the arm
counts at its actual distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class ReachSphere:
    """An arm's reach: every point of its geometry stays within ``radius`` [m] of ``centre``
    (world frame [m]), at any joint values within or beyond the limits."""

    centre: np.ndarray
    radius: float


def _corners_radius(geom: pin.GeometryObject) -> float:
    """Farthest corner of the geometry's local bounding box from its parent joint's origin."""
    shape = geom.geometry
    shape.computeLocalAABB()
    lo, hi = np.asarray(shape.aabb_local.min_), np.asarray(shape.aabb_local.max_)
    pts = np.array(
        [[(lo, hi)[b][i] for i, b in enumerate(bits)] for bits in product((0, 1), repeat=3)]
    )
    world = pts @ geom.placement.rotation.T + geom.placement.translation
    return float(np.max(np.linalg.norm(world, axis=1)))


def reach_spheres(scene) -> list[ReachSphere]:
    """The reach sphere of each arm of ``scene`` (a :class:`~multiarm_sca.scene.Scene`)."""
    model = scene.model
    data = model.createData()
    q = scene.to_pinocchio(scene.home)
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, scene.geom_model, scene.geom_model.createData(), q)
    # chain length from the joint origin up to each joint, per arm
    out = []
    for a, arm in enumerate(scene.arms):
        first = model.getJointId(f"{arm.robot}/{arm.joints[0]}")
        centre = data.oMi[first].translation.copy()
        reach = np.zeros(model.njoints)
        for jid in range(1, model.njoints):
            parent = model.parents[jid]
            if jid == first:
                reach[jid] = 0.0
            elif reach[parent] >= 0 and _below(model, jid, first):
                offset = np.linalg.norm(model.jointPlacements[jid].translation)
                reach[jid] = reach[parent] + offset
        radius = 0.0
        for g, geom in enumerate(scene.geom_model.geometryObjects):
            if scene.geometry_owner[g] != a:
                continue
            jid = geom.parentJoint
            if jid > 0 and _below(model, jid, first):
                r = reach[jid] + _corners_radius(geom)
            else:  # fixed with respect to the world: its actual distance
                oMg = data.oMi[jid] * geom.placement
                r = float(np.linalg.norm(oMg.translation - centre)) + _corners_radius_local(geom)
            radius = max(radius, r)
        out.append(ReachSphere(centre, radius + 2.0 * scene.geometry.inflation))
    return out


def _corners_radius_local(geom: pin.GeometryObject) -> float:
    """Farthest corner of the geometry's local bounding box from the geometry's own origin."""
    shape = geom.geometry
    shape.computeLocalAABB()
    lo, hi = np.asarray(shape.aabb_local.min_), np.asarray(shape.aabb_local.max_)
    return float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))))


def _below(model: pin.Model, jid: int, ancestor: int) -> bool:
    """Joint ``jid`` is ``ancestor`` or moves with it."""
    return ancestor in list(model.supports[jid])


def reachable_pairs(scene) -> list[tuple[int, int]]:
    """The arm pairs ``(a, b)``, a < b, whose reach spheres overlap (they may touch)."""
    spheres = reach_spheres(scene)
    return [
        (a, b)
        for a, b in scene.arm_pairs
        if np.linalg.norm(spheres[a].centre - spheres[b].centre)
        <= spheres[a].radius + spheres[b].radius
    ]
