"""Close-work scenario: reproducible pose episodes whose goal has a small exact clearance, and
their closed loop (the near-field controller reaches the pose without contact)."""

from __future__ import annotations

import numpy as np
import pytest

from multiarm_sca.runtime import NearField, SelfCollisionController
from multiarm_sca.sim.close_work import run_pose_episode
from multiarm_sca.sim.scenarios import (
    CLOSE_CLEARANCE,
    START_CLEARANCE,
    ScenarioBuilder,
    close_work_episode,
)


@pytest.fixture(scope="module")
def builder(panda_pair):
    return ScenarioBuilder(panda_pair, duration=2.5)


def test_episodes_are_reproducible_and_have_small_goal_clearance(panda_pair, builder):
    a, b = close_work_episode(builder, 3), close_work_episode(builder, 3)
    np.testing.assert_array_equal(a.q0, b.q0)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    gt = builder.gt
    for seed in range(3):
        ep = close_work_episode(builder, seed)
        assert not gt.collided(ep.q_goal)
        assert CLOSE_CLEARANCE[0] <= gt.min_clearance(ep.q_goal) <= CLOSE_CLEARANCE[1]
        assert gt.min_clearance(ep.q0) >= START_CLEARANCE
        R = ep.rotations
        np.testing.assert_allclose(
            R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
        )


def test_near_field_controller_reaches_the_pose_without_contact(panda_pair, builder):
    ep = close_work_episode(builder, 0)
    ctrl = SelfCollisionController(panda_pair, [], twist=True, near_field=NearField(panda_pair))
    rec = run_pose_episode(panda_pair, ctrl, ep, ground_truth=builder.gt)
    assert rec.reached and rec.contact_steps == 0
    assert rec.min_clearance >= 0.0
    # a 50 mm margin is kept too (the redundant arms find other postures for nearly the same
    # hand poses)
    wide = SelfCollisionController(
        panda_pair, [], twist=True, near_field=NearField(panda_pair, activation=0.08), margin=0.05
    )
    far = run_pose_episode(panda_pair, wide, ep, ground_truth=builder.gt)
    assert far.contact_steps == 0 and far.min_clearance >= 0.05 - 1e-3
    assert far.final_clearance > rec.final_clearance + 0.02


def test_close_work_on_a_task_frame_that_shares_its_name_with_a_joint():
    """The Z1's task frame ``gripperStator`` is a link and a joint of the same name: Pinocchio's
    getFrameId refuses the name, the scenarios take the link's frame (as the scene does)."""
    from multiarm_sca.scene import load_scene
    from multiarm_sca.scene.errors import SceneError
    from multiarm_sca.scene.keypoints import existing_frame_id
    from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

    z1 = load_scene("examples/scenes/z1-pair.toml")
    name = z1.arms[0].task_frame
    with pytest.raises(ValueError, match="Several frames match"):
        z1.model.getFrameId(name)
    fid = existing_frame_id(z1.model, name)
    assert str(z1.model.frames[fid].type).endswith("BODY")
    with pytest.raises(SceneError, match="no frame 'nowhere'"):
        existing_frame_id(z1.model, "nowhere")
    ep = close_work_episode(ScenarioBuilder(z1), 0)
    assert np.isfinite(ep.q0).all()
