"""3-D streamlines of a modulated DS around obstacles, and the obstacles' surfaces.

The flow is the runtime's ``ModulatedDS`` (``multiarm_sca.runtime.modulation``), integrated
with its RK4 ``integrate`` from seeds spread over a box around the obstacles and the
attractor; a line stops where it would enter an obstacle (Γ_obstacle < 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from multiarm_sca.viz.errors import ViewerError
from multiarm_sca.viz.meshes import sphere_mesh

#: seeds, integration step [s] and steps of the default streamlines
N_SEEDS = 120
DT = 0.05
N_STEPS = 160


@dataclass
class Streamlines:
    """Polylines of the flow: ``points`` (S, 2, 3) segments [m] and ``speed`` (S,) [m/s]."""

    points: np.ndarray
    speed: np.ndarray


def seed_box(centres: np.ndarray, attractor: np.ndarray, pad: float = 0.25) -> np.ndarray:
    """(2, 3) lower and upper corner of a box around the obstacle centres and the attractor."""
    P = np.vstack([centres, attractor[None]])
    return np.stack([P.min(axis=0) - pad, P.max(axis=0) + pad])


def compute_streamlines(
    ds,
    box: np.ndarray,
    n_seeds: int = N_SEEDS,
    dt: float = DT,
    n_steps: int = N_STEPS,
    t: float = 0.0,
    seed: int = 0,
) -> Streamlines:
    """Integrate ``ds`` (``evaluate(X, t)``, X (N, 3)) from ``n_seeds`` uniform seeds in
    ``box`` (outside the obstacles) for ``n_steps`` steps of ``dt`` [s], the obstacles frozen
    at time ``t``."""
    from multiarm_sca.runtime.modulation import integrate

    rng = np.random.default_rng(seed)
    X0 = rng.uniform(box[0], box[1], size=(4 * n_seeds, 3))
    if ds.obstacles:
        X0 = X0[ds.gammas(X0, t).min(axis=1) > 1.05]
    X0 = X0[:n_seeds]
    if len(X0) == 0:
        raise ViewerError("no streamline seed outside the obstacles: enlarge the box")
    _, X = integrate(lambda Y, _s: ds.evaluate(Y, t), X0, dt, n_steps)  # (n_steps+1, N, 3)
    inside = np.zeros(X.shape[:2], dtype=bool)
    if ds.obstacles:
        flat = X.reshape(-1, 3)
        inside = (ds.gammas(flat, t).min(axis=1) < 1.0).reshape(X.shape[:2])
    # a segment is kept until its line first enters an obstacle
    entered = np.cumsum(inside, axis=0) > 0
    keep = ~(entered[1:] | entered[:-1])
    seg = np.stack([X[:-1], X[1:]], axis=2)  # (n_steps, N, 2, 3)
    length = np.linalg.norm(seg[:, :, 1] - seg[:, :, 0], axis=-1)
    keep &= length > 1e-5  # drop the still tail at the attractor
    return Streamlines(points=seg[keep].astype(np.float32), speed=length[keep] / dt)


def speed_colors(speed: np.ndarray) -> np.ndarray:
    """RGB uint8 (S, 3): dark blue (slow) to teal (fast), on a log scale (dark enough to show
    on the viewer's white background)."""
    s = np.log1p(np.asarray(speed, dtype=float))
    s = (s - s.min()) / max(float(np.ptp(s)), 1e-12) if s.size else s
    lo = np.array([35, 30, 120], float)
    hi = np.array([0, 165, 140], float)
    return (lo + s[:, None] * (hi - lo)).round().astype(np.uint8)


def obstacle_mesh(obstacle, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The surface Γ_obstacle = 1 at time t [s] (its margin included: the surface the flow
    goes around): an icosphere pushed onto it along rays from the reference point."""
    V, F = sphere_mesh(3)
    obstacle.at_time(t)
    S = obstacle.surface_point(obstacle.center + V)
    return np.asarray(S, dtype=np.float32), F


def parse_point(text: str, what: str) -> np.ndarray:
    """A 3-vector from ``"x,y,z"`` [m], or a ViewerError naming ``what``."""
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise ViewerError(f"{what} must be three numbers x,y,z, got '{text}'") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ViewerError(f"{what} must be three finite numbers x,y,z, got '{text}'")
    return v


def build_obstacles(specs: Sequence[str]) -> list:
    """Obstacles from JSON objects (``{"type": "sphere", "center": [...], "radius": 0.1}``,
    see :func:`multiarm_sca.runtime.modulation.build_obstacle`)."""
    import json

    from multiarm_sca.runtime.modulation import build_obstacle

    out = []
    for text in specs:
        try:
            spec = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ViewerError(f"--obstacle is not JSON ({exc}): {text}") from None
        if not isinstance(spec, dict):
            raise ViewerError(f"--obstacle must be a JSON object, got {text}")
        o = build_obstacle(spec)
        if o.dim != 3:
            raise ViewerError(f"--obstacle must be 3-D, got a {o.dim}-D {spec.get('type')}")
        out.append(o)
    return out
