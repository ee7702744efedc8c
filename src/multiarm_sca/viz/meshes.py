"""Triangle meshes of coal geometries (meshes, convex hulls and primitives) for display."""

from __future__ import annotations

import numpy as np

#: subdivisions of the sphere meshes and segments of the cylinders and capsules
SPHERE_SUBDIVISIONS = 2
SEGMENTS = 24


def geometry_mesh(geometry) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices (V, 3) float32 [m], faces (F, 3) uint32) of a coal geometry in its own frame,
    or None for a type that has no mesh here (a plane, an octree, ...)."""
    name = type(geometry).__name__
    if name.startswith("BVHModel"):
        V = np.asarray(geometry.vertices(), dtype=np.float32)
        F = np.array(
            [[t[0], t[1], t[2]] for t in map(geometry.tri_indices, range(geometry.num_tris))],
            dtype=np.uint32,
        ).reshape(-1, 3)
        return V, F
    if name.startswith("Convex"):
        return _hull(np.asarray(geometry.points(), dtype=float))
    import trimesh

    if name == "Box":
        m = trimesh.creation.box(extents=2.0 * np.asarray(geometry.halfSide))
    elif name == "Sphere":
        m = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=geometry.radius)
    elif name == "Cylinder":
        m = trimesh.creation.cylinder(
            radius=geometry.radius, height=2.0 * geometry.halfLength, sections=SEGMENTS
        )
    elif name == "Capsule":
        m = trimesh.creation.capsule(
            radius=geometry.radius, height=2.0 * geometry.halfLength, count=[SEGMENTS, SEGMENTS]
        )
    elif name == "Ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=1.0)
        m.apply_scale(np.asarray(geometry.radii))
    else:
        return None
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.convex.convex_hull(points)
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def sphere_mesh(subdivisions: int = SPHERE_SUBDIVISIONS) -> tuple[np.ndarray, np.ndarray]:
    """A unit icosphere: (vertices, faces)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.uint32)
