"""The IK peers behind our controller's interface: their q̇ (scene order) moves the hands as
asked, and mink runs a short MuJoCo episode without contact."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the MuJoCo physics needs the [physics] extra (mujoco)")
pytest.importorskip("mink", reason="the mink peer needs the [bench] extra (mink)")
pytest.importorskip("pink", reason="the pink peer needs the [bench] extra (pin-pink)")

from multiarm_sca.bench.ik_peers import MinkController, PinkController
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.sim import ScenarioBuilder, run_episode
from multiarm_sca.sim.episode import EpisodeSettings
from multiarm_sca.sim.physics import PhysicsModel, PhysicsStepper

DT = 0.002


@pytest.fixture(scope="module")
def physics(panda_pair):
    return PhysicsModel(panda_pair)


def _hand_velocity(scene, q, qdot, h=1e-5):
    kin = scene.kinematics()
    kin.update(q)
    x0 = kin.task_positions().copy()
    kin.update(q + h * qdot)
    return (kin.task_positions() - x0) / h


@pytest.mark.parametrize("peer", ["mink", "pink"])
def test_peer_step_moves_the_hands_as_asked(panda_pair, physics, peer):
    """Hands far apart: the left hand asked up at 5 cm/s, the right one to stay; the peer's
    q̇ in scene order gives that hand velocity (first order)."""
    q = ScenarioBuilder(panda_pair).episode("swap", 0).q0
    if peer == "mink":
        ctrl = MinkController(physics, twist=False, dt=DT)
    else:
        ctrl = PinkController(panda_pair, NearField(panda_pair).geom_model, twist=False, dt=DT)
    xdot = np.array([[0.0, 0.0, 0.05], [0.0, 0.0, 0.0]])
    res = ctrl.step(q, xdot)
    assert res.status == "solved"
    v = _hand_velocity(panda_pair, q, res.qdot)
    # pink's barrier adds its safe-displacement regularisation: a few mm/s off the target
    np.testing.assert_allclose(v, xdot, atol=2e-3 if peer == "mink" else 1e-2)
    assert v[0] @ xdot[0] / (np.linalg.norm(v[0]) * 0.05) > 0.95


def test_mink_runs_a_short_physics_episode(panda_pair, physics):
    builder = ScenarioBuilder(panda_pair, duration=0.3)
    ctrl = MinkController(physics, twist=False, dt=DT)
    stepper = PhysicsStepper(panda_pair, ctrl, DT, physics=physics)
    rec = run_episode(
        panda_pair, ctrl, builder.episode("swap", 0), EpisodeSettings(dt=DT),
        ground_truth=builder.gt, stepper=stepper,
    )  # fmt: skip
    start = np.linalg.norm(rec.hands[0] - rec.targets[0], axis=1)
    end = np.linalg.norm(rec.hands[-1] - rec.targets[-1], axis=1)
    assert np.all(end < start - 0.03)
    assert rec.summary["mujoco_contact_steps"] == 0 and not rec.summary["collided"]
