"""Rigid bodies of a scene's collision geometry, their bounding capsules, and the body pairs
between two arms: the geometric frame of the learned clearance model.

A *body* is the set of collision geometries of one arm attached to the same link (Pinocchio
frame); it moves with that link's parent joint. Its vertices (mesh vertices, box corners) are
expressed in the parent joint's frame (``geometry.placement`` applied), so a body point ``p``
is at ``oMi[joint] · p`` in the world.

Each body gets a bounding capsule, fitted to its vertices: axis along the principal direction
of the vertices, radius the largest distance of a vertex from that axis, and the segment
``[a, b]`` the shortest one on the axis that keeps every vertex within the radius (so every
vertex, hence the convex hull of the body, is inside the capsule: the capsule distance of two
bodies is a lower bound of their mesh distance). Four *key points* describe the body's pose:
the segment ends and two points at one radius from the segment's middle along the other two
principal directions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.errors import SceneError

#: key points per body (segment ends, two off-axis points)
N_BODY_POINTS = 4


@dataclass(frozen=True)
class Bodies:
    """The bodies of a scene (see the module docstring).

    Attributes:
        names: body names (``arm/link``).
        arm: (n_bodies,) owner arm index.
        joint: (n_bodies,) Pinocchio joint index the body moves with.
        geometries: geometry indices of each body.
        segments: (n_bodies, 2, 3) capsule segment ends in the joint frame [m].
        radius: (n_bodies,) capsule radii [m].
        points: (n_bodies, 4, 3) key points in the joint frame [m].
        vertices: per body, (n_v, 3) vertices in the joint frame [m].
    """

    names: tuple[str, ...]
    arm: np.ndarray
    joint: np.ndarray
    geometries: tuple[tuple[int, ...], ...]
    segments: np.ndarray
    radius: np.ndarray
    points: np.ndarray
    vertices: tuple[np.ndarray, ...]


def geometry_vertices(geometry) -> np.ndarray:
    """Vertices (n, 3) [m] of a coal geometry in its own frame: mesh vertices, box corners,
    or points sampled on spheres, cylinders and capsules (their bounding capsule is then
    exact to the sampling)."""
    kind = type(geometry).__name__
    if kind.startswith("BVHModel") or kind.startswith("Convex"):
        pts = geometry.vertices() if kind.startswith("BVHModel") else geometry.points()
        return np.asarray(pts, dtype=float).reshape(-1, 3).copy()
    if kind == "Box":
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        return signs * np.asarray(geometry.halfSide, dtype=float)
    if kind in ("Sphere", "Cylinder", "Capsule"):
        r = float(geometry.radius)
        h = 0.0 if kind == "Sphere" else float(geometry.halfLength)
        ang = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros_like(ang)], axis=1)
        z = np.array([-h, h]) if kind != "Sphere" else np.array([0.0])
        pts = [ring + np.array([0.0, 0.0, zz]) for zz in z]
        if kind != "Cylinder":
            pts.append(np.array([[0.0, 0.0, z.min() - r], [0.0, 0.0, z.max() + r]]))
        return np.vstack(pts)
    raise SceneError(f"no vertices for {kind} geometry")


def fit_capsule(V: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Bounding capsule of the points V (n, 3): ``(segment (2, 3), radius, axes (3, 3))``.

    ``axes`` are the principal directions (rows, largest spread first). Every point is within
    ``radius`` of the segment.
    """
    V = np.asarray(V, dtype=float)
    c = V.mean(axis=0)
    _, _, axes = np.linalg.svd(V - c, full_matrices=False)
    if axes.shape[0] < 3:  # fewer than 3 points: complete the frame
        axes = np.linalg.qr(np.vstack([axes, np.eye(3)]).T)[0].T[:3]
    e = axes[0]
    s = (V - c) @ e
    rho = np.linalg.norm((V - c) - np.outer(s, e), axis=1)
    r = float(rho.max())
    reach = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
    s1 = float(np.max(s - reach))
    s0 = float(np.min(s + reach))
    if s0 > s1:  # a sphere: one centre on the axis
        m = 0.5 * (s0 + s1)
        s0 = s1 = m
        r = float(np.linalg.norm(V - (c + m * e), axis=1).max())
    seg = np.stack([c + s0 * e, c + s1 * e])
    return seg, r, axes


def scene_bodies(scene) -> Bodies:
    """The bodies of ``scene`` (geometries owned by one arm, grouped by link)."""
    gm = scene.geom_model
    groups: dict[tuple[int, int], list[int]] = {}
    for g, obj in enumerate(gm.geometryObjects):
        owner = int(scene.geometry_owner[g])
        if owner < 0:
            continue
        groups.setdefault((owner, int(obj.parentFrame)), []).append(g)
    names, arm, joint, geoms, segs, radii, points, verts = [], [], [], [], [], [], [], []
    for (owner, frame), members in sorted(groups.items()):
        objs = [gm.geometryObjects[g] for g in members]
        jid = {int(o.parentJoint) for o in objs}
        if len(jid) != 1:
            raise SceneError(f"link {scene.model.frames[frame].name} has geometries on 2 joints")
        V = np.vstack(
            [
                geometry_vertices(o.geometry) @ o.placement.rotation.T + o.placement.translation
                for o in objs
            ]
        )
        seg, r, axes = fit_capsule(V)
        mid = seg.mean(axis=0)
        pts = np.stack([seg[0], seg[1], mid + r * axes[1], mid + r * axes[2]])
        names.append(f"{scene.arms[owner].name}/{scene.model.frames[frame].name.split('/')[-1]}")
        arm.append(owner)
        joint.append(jid.pop())
        geoms.append(tuple(members))
        segs.append(seg)
        radii.append(r)
        points.append(pts)
        verts.append(V)
    return Bodies(
        names=tuple(names),
        arm=np.asarray(arm, dtype=np.intp),
        joint=np.asarray(joint, dtype=np.intp),
        geometries=tuple(geoms),
        segments=np.asarray(segs),
        radius=np.asarray(radii),
        points=np.asarray(points),
        vertices=tuple(verts),
    )


def body_pairs(scene, bodies: Bodies, arm_pair: tuple[int, int]) -> np.ndarray:
    """(n_pairs, 2) body indices ``(i, j)``, i of arm ``a``, j of arm ``b`` (``a < b``), that
    have at least one checked collision pair between their geometries."""
    a, b = arm_pair
    geom_body = {g: k for k, gs in enumerate(bodies.geometries) for g in gs}
    out = set()
    for k in scene.pair_collision_indices[(a, b)]:
        gi, gj = scene.collision_pairs[int(k)]
        bi, bj = geom_body.get(gi), geom_body.get(gj)
        if bi is None or bj is None:
            continue
        if bodies.arm[bi] == b:
            bi, bj = bj, bi
        out.add((bi, bj))
    return np.asarray(sorted(out), dtype=np.int64).reshape(-1, 2)


def joint_placements(model, data) -> tuple[np.ndarray, np.ndarray] | None:
    """Read-only views ``(R (njoints, 3, 3), t (njoints, 3))`` of ``data.oMi``, or None.

    Pinocchio keeps the joint placements in one contiguous vector; when each rotation and
    translation view is evenly strided (checked here against one-by-one reads after a
    forward-kinematics pass), two strided views read all of them without a Python loop.
    """
    oMi = data.oMi
    nj = model.njoints
    Rs = [oMi[i].rotation for i in range(nj)]
    ts = [oMi[i].translation for i in range(nj)]

    def addr(v: np.ndarray) -> int:
        return int(v.__array_interface__["data"][0])

    R0, t0 = Rs[0], ts[0]
    if R0.dtype != np.float64 or t0.dtype != np.float64 or nj < 2:
        return None
    stride = addr(Rs[1]) - addr(R0)
    if stride <= 0 or stride % 8:
        return None
    for i in range(nj):
        if addr(Rs[i]) != addr(R0) + i * stride or addr(ts[i]) != addr(t0) + i * stride:
            return None
    R = np.lib.stride_tricks.as_strided(
        R0, shape=(nj, 3, 3), strides=(stride, *R0.strides), writeable=False
    )
    t = np.lib.stride_tricks.as_strided(
        t0, shape=(nj, 3), strides=(stride, *t0.strides), writeable=False
    )
    q = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
    pin.forwardKinematics(model, data, np.where(np.isfinite(q), q, 0.0))
    ok = all(
        np.array_equal(R[i], oMi[i].rotation) and np.array_equal(t[i], oMi[i].translation)
        for i in range(nj)
    )
    return (R, t) if ok else None
