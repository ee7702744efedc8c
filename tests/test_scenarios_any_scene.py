"""Scenarios on any scene: the frame the endpoints are drawn in is fitted to the arms' sampled
reach, so every scenario yields valid episodes on every example scene, on a UR10 facing a UR3
(whose hands meet near the UR3) and, unchanged, on panda-pair."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multiarm_sca.scene import load_scene
from multiarm_sca.sim import scenarios
from multiarm_sca.sim.scenarios import (
    CLOSE_CLEARANCE,
    CLOSE_WORK,
    START_CLEARANCE,
    ScenarioBuilder,
    _Frame,
    close_work_episode,
    scenario_names,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "scenes"
SCENES = sorted(EXAMPLES.glob("*.toml"))
DURATION = 2.0


@pytest.fixture(scope="module", params=SCENES, ids=lambda p: p.stem)
def builder(request):
    return ScenarioBuilder(load_scene(request.param), duration=DURATION)


def test_every_scenario_yields_a_valid_episode_on_every_example_scene(builder):
    sc, gt = builder.scene, builder.gt
    for name in scenario_names("every"):
        if name == CLOSE_WORK:
            ep = close_work_episode(builder, 0)
            assert CLOSE_CLEARANCE[0] <= ep.goal_clearance <= CLOSE_CLEARANCE[1]
            assert not gt.collided(ep.q_goal)
        else:
            ep = builder.episode(name, 0)
            assert len(ep.targets) == len(sc.arms)
            if name not in ("random", "same-point", "joint-collide"):  # (goals in contact)
                assert builder._goal_free(ep.q0, ep.targets), name
        assert np.all(ep.q0 >= sc.lower) and np.all(ep.q0 <= sc.upper)
        assert not gt.collided(ep.q0), name
        assert gt.min_clearance(ep.q0) >= START_CLEARANCE, name


def test_the_frame_of_a_ur10_facing_a_ur3_moves_towards_the_ur3():
    scene = load_scene(EXAMPLES / "ur10-ur3.toml")
    builder = ScenarioBuilder(scene, duration=DURATION)
    shoulders = _Frame(scene)
    ur10, ur3 = builder.reach
    assert ur10.outer > 2 * ur3.outer  # the sampled reaches: a long arm and a short one
    # the shoulder frame's draws leave the UR3's reach; the fitted frame's stay in both
    assert builder.frame_score(shoulders) < scenarios.FIT_GOOD
    assert builder.frame_score(builder.frame) >= scenarios.FIT_GOOD
    offset = (builder.frame.m - shoulders.m) @ shoulders.u
    assert offset > 0.05  # towards shoulder 1, the UR3
    for name in scenarios.FIT_SCENARIOS:
        ep = builder.episode(name, 1)
        for k, reach in enumerate(builder.reach):
            assert reach.contains(ep.targets[k].position(DURATION))[0], name


def test_panda_pair_keeps_the_shoulder_frame(panda_pair):
    builder = ScenarioBuilder(panda_pair, duration=DURATION)
    shoulders = _Frame(panda_pair)
    assert builder.frame.D == shoulders.D == pytest.approx(1.0)
    assert np.array_equal(builder.frame.m, shoulders.m)
    # the reach of a Panda's hand, from sampled configurations: about 0.85 m plus the hand
    for reach in builder.reach:
        assert 0.85 < reach.outer < 1.0
