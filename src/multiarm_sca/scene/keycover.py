"""Key points that see all of an arm's geometry: the link-centre points ``scene init`` adds to
the automatic joint-origin key points.

Joint origins alone leave two gaps that a Γ model cannot learn around:

* **far geometry**: a body whose centre stays more than :data:`COVER_RADIUS` from every key
  point of its arm (Baxter's upper-shoulder column: 0.24 m from the nearest joint origin);
* **unseen joints**: a joint that moves no key point, so Γ does not depend on it at all. The
  last joint of a wrist usually turns about an axis through the last joint origins and the
  task frame (Panda joint 7, UR wrist 3, Baxter w2), while the fingers or the hand it turns are
  off that axis.

:func:`covering_frames` adds, for each gap, the ``<link>@centre`` key point (the centre of the
bounding box of the link's collision geometry, :func:`~.keypoints.add_centre_frames`) that
closes it: the farthest uncovered body first, until every body is within :data:`COVER_RADIUS`;
then for each unseen joint the body it moves whose centre moves fastest with it (at least
:data:`MIN_LEVER` [m/rad]).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.keypoints import CENTRE, box_centre, frame_id

if TYPE_CHECKING:
    from multiarm_sca.scene.scene import Scene

#: a body whose centre is farther [m] than this from every key point of its arm gets one
COVER_RADIUS = 0.15
#: a centre point moving slower [m/rad] than this with an unseen joint does not see it
MIN_LEVER = 0.005
#: configurations the distances and speeds are measured at (uniform within the limits)
SAMPLES = 8
#: joint step [rad or m] of the finite difference that measures a centre's speed
STEP = 1e-4


def _link_centres(scene: Scene, arm: int) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The links with collision geometry of ``arm``: names, parent joints and the bounding-box
    centre of each link's shapes in its joint frame (k, 3)."""
    model, geom = scene.model, scene.geom_model
    by_link: dict[str, list[pin.GeometryObject]] = {}
    for g, obj in enumerate(geom.geometryObjects):
        if scene.geometry_owner[g] == arm:
            by_link.setdefault(model.frames[obj.parentFrame].name, []).append(obj)
    names = sorted(by_link)
    joints = np.array([by_link[n][0].parentJoint for n in names], dtype=int)
    return names, joints, np.array([box_centre(by_link[n]) for n in names])


def covering_frames(scene: Scene, arm: int, seed: int = 0) -> tuple[str, ...]:
    """The ``<link>@centre`` key points (robot prefix included, in the order they are chosen)
    that close the far-geometry and unseen-joint gaps of ``arm``'s current key points; empty
    when there is none. Deterministic for a given ``seed``."""
    model = scene.model
    data = model.createData()
    names, joints, local = _link_centres(scene, arm)
    if not names:
        return ()
    a = scene.arms[arm]
    points = [frame_id(model, f) for f in a.feature_frames]
    rng = np.random.default_rng(seed)
    Q = rng.uniform(scene.lower, scene.upper, size=(SAMPLES, scene.n_active))

    def centres_at(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, scene.to_pinocchio(q[None])[0])
        return np.array(
            [data.oMi[int(j)].act(c) for j, c in zip(joints, local, strict=True)]
        ).reshape(-1, 3)

    def key_points_at() -> np.ndarray:
        return np.array([data.oMf[int(f)].translation for f in points if f is not None])

    C = np.empty((SAMPLES, len(names), 3))
    P = []
    for s, q in enumerate(Q):
        C[s] = centres_at(q)
        P.append(key_points_at())
    chosen: list[int] = []
    # far geometry: the worst-covered centre first, until every centre is within the radius
    while True:
        gaps = np.zeros(len(names))
        for s in range(SAMPLES):
            refs = np.concatenate([P[s].reshape(-1, 3), C[s, chosen]])
            gaps = np.maximum(gaps, np.linalg.norm(C[s, :, None] - refs[None], axis=2).min(1))
        worst = int(np.argmax(gaps))
        if gaps[worst] <= COVER_RADIUS:
            break
        chosen.append(worst)
    # unseen joints: neither a key point nor a chosen centre moves with them
    for col in range(a.index.start, a.index.stop):
        lever = np.zeros(len(names))
        seen = 0.0
        for s, q in enumerate(Q):
            q1 = q.copy()
            q1[col] += STEP if q[col] + STEP <= scene.upper[col] else -STEP
            C1 = centres_at(q1)
            moved = np.linalg.norm(key_points_at() - P[s], axis=1)
            seen = max(seen, float(moved.max(initial=0.0)))
            lever = np.maximum(lever, np.linalg.norm(C1 - C[s], axis=1))
        lever /= STEP
        if seen / STEP >= MIN_LEVER or (chosen and lever[chosen].max() >= MIN_LEVER):
            continue
        best = int(np.argmax(lever))
        if lever[best] >= MIN_LEVER:
            chosen.append(best)
    return tuple(names[c] + CENTRE for c in chosen)
