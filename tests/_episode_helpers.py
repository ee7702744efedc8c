"""An episode record made up for the episode-file tests (no controller run)."""

import numpy as np

from multiarm_sca.sim.episode import EpisodeRecord


def synthetic_record(scene, steps: int = 12) -> EpisodeRecord:
    """A consistent episode of ``steps`` steps at the scene's home configuration."""
    n, arms, pairs = scene.n_active, len(scene.arms), len(scene.arm_pairs)
    q = np.repeat(scene.home[None], steps + 1, axis=0)
    return EpisodeRecord(
        scenario="swap",
        seed=0,
        sca=True,
        dt=0.002,
        t=(np.arange(steps) + 1) * 0.002,
        q=q,
        qdot=np.zeros((steps, n)),
        hands=np.zeros((steps + 1, arms, 3)),
        targets=np.ones((steps + 1, arms, 3)),
        gamma=np.full((steps, pairs), np.nan),
        status=np.array(["solved"] * steps),
        latency=np.full(steps, 1e-4),
        collided=np.zeros(steps, dtype=bool),
        clearance_t=np.array([steps * 0.002]),
        clearance=np.full((1, pairs), 0.1),
        scene_name=scene.name,
        scene_fingerprint=scene.fingerprint,
    )
