"""The support gap: a vectorised lower bound of the distance of two convex hulls.

For convex sets A and B and any unit direction u, the separating-axis gap

    f(u) = min_{b ∈ B} u·b − max_{a ∈ A} u·a                                        [m]

is at most their signed distance (the distance when apart, minus the penetration depth when
they overlap), with equality at the best direction. With A and B given by their hull
vertices, f(u) needs two matrix products. The search starts from a direction (that of the
two bodies' centres) and, stage by stage, tries a cone of directions around the best one so far
(``cones[s]``: unit vectors in a frame whose z axis is the current direction) and keeps the
best. Every tried value is a lower bound, so the result is one, and the stages of finer cones
bring it close to the hull distance.

The start direction is that of the two bodies' centres, p = c_B − c_A, and every stage is a
smooth map of the previous direction (for fixed choices of the frame axis and of the best
cone direction), so the gap is a smooth function of the placements wherever those choices
and the support vertices a*, b* do not change, with the exact gradient

    ∂f/∂q = uᵀ (J_B(b*) − J_A(a*)) + (b* − a*)ᵀ (∂u/∂p) (J_B(c_B) − J_A(c_A))

(:func:`direction_jacobian` gives ∂u/∂p). Where a choice switches, f jumps by at most the
search's shortfall from the hull distance.
"""

from __future__ import annotations

import numpy as np


def cone(angles: tuple[float, ...], azimuths: int, twist: float = 0.0) -> np.ndarray:
    """Unit directions (1 + len(angles)·azimuths, 3) in the frame of the current direction
    (z): z itself, then ``azimuths`` directions at each polar angle [rad], the azimuths of
    ring r turned by ``r·twist`` [rad]."""
    out = [np.array([0.0, 0.0, 1.0])]
    for r, a in enumerate(angles):
        az = np.linspace(0.0, 2.0 * np.pi, int(azimuths), endpoint=False) + r * twist
        ring = np.stack(
            [np.sin(a) * np.cos(az), np.sin(a) * np.sin(az), np.full_like(az, np.cos(a))], axis=1
        )
        out.extend(ring)
    return np.asarray(out)


def default_cones() -> np.ndarray:
    """The default search (3, 25, 3): a coarse cone (0.25, 0.5, 0.85 rad × 8), then two finer
    ones (0.1, 0.2 rad × 6 and 0.03, 0.06 rad × 6), padded with the centre direction."""
    stages = [
        cone((0.25, 0.5, 0.85), 8, 0.2),
        cone((0.1, 0.2), 6, 0.5),
        cone((0.03, 0.06), 6, 0.5),
    ]
    width = max(len(s) for s in stages)
    return np.stack([np.vstack([s, np.repeat(s[:1], width - len(s), 0)]) for s in stages])


def orthonormal_frame(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (n, 3) completing the unit directions u (n, 3) to right-handed
    frames (e1, e2, u)."""
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    # e1 = u × a with a the axis least aligned with u (written out: np.cross is slow on small
    # arrays)
    ax, ay = np.abs(x), np.abs(y)
    use_x = (ax <= ay) & (ax <= np.abs(z))
    use_y = ~use_x & (ay <= np.abs(z))
    e1 = np.empty_like(u)
    zero = np.zeros_like(x)
    # u × e_x = (0, z, −y); u × e_y = (−z, 0, x); u × e_z = (y, −x, 0)
    e1[:, 0] = np.where(use_x, zero, np.where(use_y, -z, y))
    e1[:, 1] = np.where(use_x, z, np.where(use_y, zero, -x))
    e1[:, 2] = np.where(use_x, -y, np.where(use_y, x, zero))
    e1 /= np.sqrt(np.einsum("ni,ni->n", e1, e1))[:, None]
    e2 = np.empty_like(u)  # u × e1
    e2[:, 0] = y * e1[:, 2] - z * e1[:, 1]
    e2[:, 1] = z * e1[:, 0] - x * e1[:, 2]
    e2[:, 2] = x * e1[:, 1] - y * e1[:, 0]
    return e1, e2


def _axis(u: np.ndarray) -> int:
    """The frame axis :func:`orthonormal_frame` uses for one direction u (3,)."""
    a = np.abs(u)
    if a[0] <= a[1] and a[0] <= a[2]:
        return 0
    return 1 if a[1] <= a[2] else 2


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def direction_jacobian(
    p: np.ndarray, cones: np.ndarray, chosen: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The final direction u (3,) of one search started from ``p / ‖p‖`` with the cone
    directions ``chosen`` (S,) at each stage, and its Jacobian ∂u/∂p (3, 3). For
    ``‖p‖ ≤ 1e-12`` (coincident centres) the start is the z axis and the Jacobian zero."""
    norm = float(np.linalg.norm(p))
    if norm <= 1e-12:
        u, J = np.array([0.0, 0.0, 1.0]), np.zeros((3, 3))
    else:
        u = p / norm
        J = (np.eye(3) - np.outer(u, u)) / norm
    for stage, k in zip(cones, chosen.tolist(), strict=True):
        c = stage[k]
        a = np.zeros(3)
        a[_axis(u)] = 1.0
        v = np.cross(u, a)
        nv = float(np.linalg.norm(v))
        e1 = v / nv
        e2 = np.cross(u, e1)
        de1 = (np.eye(3) - np.outer(e1, e1)) / nv @ -_cross_matrix(a)
        de2 = -_cross_matrix(e1) + _cross_matrix(u) @ de1
        J = (c[0] * de1 + c[1] * de2 + c[2] * np.eye(3)) @ J
        u = c[0] * e1 + c[1] * e2 + c[2] * u
    return u, J


def _stage_directions(stage: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The world directions (n, U, 3) of one search stage (U, 3) around each current
    direction u (n, 3), in the frame :func:`orthonormal_frame` gives it (z: u)."""
    e1, e2 = orthonormal_frame(u)
    return (
        stage[None, :, 0, None] * e1[:, None]
        + stage[None, :, 1, None] * e2[:, None]
        + stage[None, :, 2, None] * u[:, None]
    )


def support_gap(
    A: np.ndarray, B: np.ndarray, u: np.ndarray, cones: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Best separating-axis gaps of n pairs of vertex sets.

    Args:
        A, B: (n, V, 3) world vertices of the two hulls [m] (padding by repeated vertices
            is harmless).
        u: (n, 3) unit start directions, pointing from A towards B.
        cones: (S, U, 3) the search stages (see the module docstring).

    Returns:
        ``(gap (n,) [m], u (n, 3), ia (n,), ib (n,), chosen (S, n))``: the best gap found (a
        lower bound of the signed hull distance), its direction, the indices of the support
        vertices of A and B, and the cone direction chosen at each stage.
    """
    n = len(u)
    rows = np.arange(n)
    At = A.transpose(0, 2, 1)
    Bt = B.transpose(0, 2, 1)
    best = None
    chosen = np.empty((len(cones), n), dtype=np.intp)
    for s_, stage in enumerate(cones):
        D = _stage_directions(stage, u)  # (n, U, 3)
        pa = np.matmul(D, At)  # (n, U, V)
        pb = np.matmul(D, Bt)
        f = pb.min(axis=2) - pa.max(axis=2)
        k = np.argmax(f, axis=1)
        chosen[s_] = k
        u = D[rows, k]
        best = (f[rows, k], pa[rows, k], pb[rows, k])
    assert best is not None
    gap, pa_k, pb_k = best
    return gap, u, np.argmax(pa_k, axis=1), np.argmin(pb_k, axis=1), chosen


def support_gap_local(
    Ha: np.ndarray,
    Hb: np.ndarray,
    Ra: np.ndarray,
    ta: np.ndarray,
    Rb: np.ndarray,
    tb: np.ndarray,
    u: np.ndarray,
    cones: np.ndarray,
) -> np.ndarray:
    """:func:`support_gap`'s gap for many placements of one pair of vertex sets: Ha (Va, 3)
    and Hb (Vb, 3) in their own frames, placed at (Ra, ta) and (Rb, tb) ((n, 3, 3), (n, 3));
    the directions are turned into each body's frame, so each stage is one matrix product
    per body. Returns the gaps (n,) [m]."""
    n = len(u)
    rows = np.arange(n)
    HaT, HbT = np.ascontiguousarray(Ha.T), np.ascontiguousarray(Hb.T)
    gap = np.empty(n)
    for stage in cones:
        D = _stage_directions(stage, u)  # (n, U, 3) world directions
        U = D.shape[1]
        # u·(R h + t) = (Rᵀu)·h + u·t
        # (einsum: much faster than BLAS for an inner dimension of 3)
        pa = np.einsum("nd,dv->nv", np.matmul(D, Ra).reshape(n * U, 3), HaT).max(axis=1)
        pa = pa.reshape(n, U) + np.einsum("nud,nd->nu", D, ta)
        pb = np.einsum("nd,dv->nv", np.matmul(D, Rb).reshape(n * U, 3), HbT).min(axis=1)
        pb = pb.reshape(n, U) + np.einsum("nud,nd->nu", D, tb)
        f = pb - pa
        k = np.argmax(f, axis=1)
        u = D[rows, k]
        gap = f[rows, k]
    return gap
