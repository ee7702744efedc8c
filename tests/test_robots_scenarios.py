"""Closed-loop scenarios on arms of any size: crossed goals for a small arm (Z1), and the
7-joint scenes keep their episodes."""

from pathlib import Path

import numpy as np

from multiarm_sca.runtime.ds import TargetTrajectory
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import scenarios
from multiarm_sca.sim.scenarios import GOAL_SEEDS, GOAL_SEEDS_NO_READY, ScenarioBuilder

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "scenes"


def _seeds_tried(monkeypatch, scene) -> int:
    """IK seeds ``_goal_free`` tries (besides q0) for a goal no configuration reaches."""
    builder = ScenarioBuilder(scene, duration=1.0)
    calls = []
    real = scenarios._ik_seed

    def counting(sc, rng, spread=0.25):
        calls.append(spread)
        return real(sc, rng, spread)

    monkeypatch.setattr(scenarios, "solve_ik", lambda *a, **k: _NotConverged())
    monkeypatch.setattr(scenarios, "_ik_seed", counting)
    far = tuple(TargetTrajectory.constant(np.array([9.0, 9.0, 9.0])) for _ in scene.arms)
    assert not builder._goal_free(scene.home, far)
    return len(calls)


class _NotConverged:
    converged = False


def test_seed_count_depends_on_a_ready_posture(monkeypatch):
    assert _seeds_tried(monkeypatch, load_scene("panda-pair")) == GOAL_SEEDS - 1
    z1 = load_scene(EXAMPLES / "z1-pair.toml")
    assert _seeds_tried(monkeypatch, z1) == GOAL_SEEDS_NO_READY - 1


def test_small_arms_get_a_crossed_episode():
    scene = load_scene(EXAMPLES / "z1-pair.toml")
    builder = ScenarioBuilder(scene, duration=2.0)
    ep = builder.episode("cross", 0)
    assert not builder.gt.collided(ep.q0)
    assert builder.gt.min_clearance(ep.q0) >= scenarios.START_CLEARANCE
    assert builder._goal_free(ep.q0, ep.targets)
