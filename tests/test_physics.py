"""The MuJoCo closed loop: the compiled scene, the servo's tracking, latency, encoder noise,
measured velocities, contacts, and the CLI."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the MuJoCo physics needs the [physics] extra (mujoco)")

from multiarm_sca.cli import main
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ScenarioBuilder, run_episode
from multiarm_sca.sim.episode import EpisodeSettings
from multiarm_sca.sim.errors import SimulationError
from multiarm_sca.sim.physics import (
    PhysicsModel,
    PhysicsSettings,
    PhysicsStepper,
    accepts_measured_velocity,
    motion_metrics,
)
from multiarm_sca.sim.runner import RunSettings, build_controller

DT = 0.001  # [s] the controller at 1 kHz


@pytest.fixture(scope="module")
def physics(panda_pair):
    return PhysicsModel(panda_pair)


class ConstantController:
    """Commands the same q̇ every tick and records what it was given."""

    def __init__(self, qdot: np.ndarray, measured: bool = False):
        self.qdot = np.asarray(qdot, dtype=float)
        self.seen: list[np.ndarray] = []
        self.velocities: list[np.ndarray | None] = []
        if measured:
            self.step = self._step_measured  # type: ignore[method-assign]

    def step(self, q, xdot_des):
        return self._record(q)

    def _record(self, q):
        self.seen.append(np.array(q))
        return SimpleNamespace(qdot=self.qdot, status="solved", gamma=np.zeros(0))

    def _step_measured(self, q, xdot_des, qdot_measured=None):
        self.velocities.append(None if qdot_measured is None else np.array(qdot_measured))
        return self._record(q)


def _free_q(scene, builder) -> np.ndarray:
    return builder.episode("swap", 0).q0


def test_compiled_scene_has_the_scene_joints_in_scene_order(panda_pair, physics):
    """14 joints (fingers welded), and the hands where Pinocchio puts them at random q."""
    m = physics.model
    assert m.nv == panda_pair.n_active == 14 and m.nu == 14
    rng = np.random.default_rng(3)
    kin = panda_pair.kinematics()
    data = physics.new_data()
    for _ in range(3):
        q = rng.uniform(panda_pair.lower, panda_pair.upper)
        physics.set_state(data, q)
        kin.update(q)
        mj = np.array([data.xpos[b] for b in physics.task_bodies])
        np.testing.assert_allclose(mj, kin.task_positions(), atol=1e-9)
    np.testing.assert_allclose(physics.effort, [87] * 4 + [12] * 3 + [87] * 4 + [12] * 3)
    assert set(physics.geom_arm) == {0, 1}


def test_locked_joint_is_welded_at_its_fixed_value(tmp_path):
    """A finger locked at 3 cm sits where the scene's model puts it."""
    import pinocchio as pin

    with open(load_scene("panda-pair").spec.source) as f:
        toml = f.read().replace("panda_finger_joint1 = 0.0", "panda_finger_joint1 = 0.03")
    path = tmp_path / "open-hands.toml"
    path.write_text(toml)
    scene = load_scene(path)
    ph = PhysicsModel(scene)
    q = 0.5 * (scene.lower + scene.upper)
    data = ph.new_data()
    ph.set_state(data, q)
    pdata = scene.model.createData()
    pin.framesForwardKinematics(scene.model, pdata, scene.to_pinocchio(q))
    for name in ("left/panda_leftfinger", "right/panda_leftfinger"):
        body = ph.model.body(name).id
        frame = scene.model.getFrameId(name)
        np.testing.assert_allclose(data.xpos[body], pdata.oMf[frame].translation, atol=1e-9)
    left = ph.model.body("left/panda_leftfinger").id
    right = ph.model.body("left/panda_rightfinger").id
    assert np.linalg.norm(data.xpos[left] - data.xpos[right]) == pytest.approx(0.03, abs=1e-9)


def test_episode_tracks_the_kinematic_loop(panda_pair, physics):
    """Near-field controller, 0.5 s of a swap episode at 1 kHz with 1 tick of latency: the
    hands move toward their targets along the kinematic loop's path (within 1 cm), the servo
    follows its reference within 10 mrad, and neither MuJoCo nor coal sees a contact."""
    builder = ScenarioBuilder(panda_pair, duration=0.5)
    episode = builder.episode("swap", 0)
    settings = EpisodeSettings(dt=DT)
    run = RunSettings(scene=panda_pair, near_field=True, dt=DT)
    ctrl = build_controller(panda_pair, [], True, run)
    kinematic = run_episode(panda_pair, ctrl, episode, settings, ground_truth=builder.gt)
    ctrl.reset()
    stepper = PhysicsStepper(panda_pair, ctrl, DT, physics=physics)
    rec = run_episode(panda_pair, ctrl, episode, settings, ground_truth=builder.gt, stepper=stepper)
    start = np.linalg.norm(rec.hands[0] - rec.targets[0], axis=1)
    end = np.linalg.norm(rec.hands[-1] - rec.targets[-1], axis=1)
    assert np.all(end < start - 0.08)  # 0.5 s at up to 0.3 m/s
    # (the servo lags its reference by a tick and drives within its effort: 5 mm measured)
    assert np.abs(rec.hands - kinematic.hands).max() < 0.01
    assert rec.summary["max_tracking_error"] < 0.01
    assert rec.summary["mujoco_contact_steps"] == 0 and not rec.summary["collided"]
    assert rec.summary["sim_peak_acceleration"] > 0


def test_latency_delays_the_command(panda_pair, physics):
    """With 2 ticks of latency the arms stay at rest for 2 ticks; with 0 they move in the
    first."""
    builder = ScenarioBuilder(panda_pair, duration=0.5)
    q0 = _free_q(panda_pair, builder)
    qdot = np.full(panda_pair.n_active, 0.2)
    moved = {}
    for latency in (0, 2):
        ctrl = ConstantController(qdot)
        st = PhysicsStepper(panda_pair, ctrl, DT, PhysicsSettings(latency=latency), physics=physics)
        st.reset(q0)
        moved[latency] = [np.abs(st.advance(q0, None)[0] - q0).max() for _ in range(4)]
    assert moved[0][0] > 0.2 * 0.2 * DT
    assert max(moved[2][:2]) < 1e-9
    assert moved[2][3] > 0.2 * 0.2 * DT


def test_noise_enters_the_controllers_q_and_measured_velocity_is_passed(panda_pair, physics):
    builder = ScenarioBuilder(panda_pair, duration=0.5)
    q0 = _free_q(panda_pair, builder)
    seen = {}
    for noise in (0.0, 1e-3):
        ctrl = ConstantController(np.zeros(panda_pair.n_active), measured=True)
        assert accepts_measured_velocity(ctrl)
        st = PhysicsStepper(panda_pair, ctrl, DT, PhysicsSettings(noise=noise), physics=physics)
        st.reset(q0, seed=1)
        for _ in range(20):
            st.advance(q0, None)
        seen[noise] = np.asarray(ctrl.seen) - q0
        assert all(v is not None and v.shape == q0.shape for v in ctrl.velocities)
    assert np.abs(seen[0.0]).max() < 1e-9  # at rest, gravity compensated
    assert 0.7e-3 < seen[1e-3].std() < 1.3e-3
    assert not accepts_measured_velocity(ConstantController(np.zeros(3)))


def test_unconstrained_swap_collides_in_mujoco(panda_pair, physics):
    """Without the collision constraint the head-on swap hits: MuJoCo and coal both count it."""
    builder = ScenarioBuilder(panda_pair, duration=1.5)
    run = RunSettings(scene=panda_pair, near_field=True)
    ctrl = build_controller(panda_pair, [], False, run)
    stepper = PhysicsStepper(panda_pair, ctrl, 0.002, physics=physics)
    rec = run_episode(
        panda_pair, ctrl, builder.episode("swap", 0), EpisodeSettings(), sca=False,
        ground_truth=builder.gt, stepper=stepper,
    )  # fmt: skip
    assert rec.summary["mujoco_contact_steps"] > 0
    assert rec.summary["collided"]


def test_control_period_must_be_whole_physics_steps(panda_pair, physics):
    with pytest.raises(SimulationError, match="whole number of physics steps"):
        PhysicsStepper(panda_pair, ConstantController(np.zeros(14)), 0.0015, physics=physics)
    with pytest.raises(SimulationError, match="latency"):
        PhysicsSettings(latency=-1)


def test_motion_metrics_of_a_sine():
    """q̇ = sin(ωt): peak |q̈| = ω, peak jerk = ω², two sign changes of q̈ per period."""
    dt, w = 1e-3, 2 * np.pi
    t = np.arange(0, 2.0, dt)
    m = motion_metrics(np.sin(w * t)[:, None], dt)
    assert m["peak_acceleration"] == pytest.approx(w, rel=1e-2)
    assert m["peak_jerk"] == pytest.approx(w * w, rel=2e-2)
    assert m["sign_changes"] == pytest.approx(2.0, abs=0.6)


def test_simulate_cli_physics_exports_the_kinematic_fields(tmp_path, capsys):
    argv = ["simulate", "--scenario", "swap", "--episodes", "1", "--duration", "0.2",
            "--jobs", "1"]  # fmt: skip
    assert main([*argv, "--export", str(tmp_path / "k")]) == 0
    rc = main(
        [*argv, "--physics", "mujoco", "--latency", "2", "--noise", "1e-4", "--control-rate",
         "1000", "--export", str(tmp_path / "p")]
    )  # fmt: skip
    assert rc == 0
    assert "MuJoCo coll." in capsys.readouterr().out
    kin = np.load(tmp_path / "k" / "swap-0-sca.npz")
    phys = np.load(tmp_path / "p" / "swap-0-sca.npz")
    assert sorted(kin.files) == sorted(phys.files)
    assert phys["q"].shape == (201, 14)
    assert main([*argv, "--latency", "1"]) == 2  # latency without physics
    assert main([*argv, "--physics", "mujoco", "--control-rate", "300"]) == 1


def test_dae_meshes_go_through_coal_and_a_shared_torso_does_not_collide():
    """Baxter's collision meshes are DAE (MuJoCo reads STL/OBJ only): they are passed as
    vertices and faces; its torso belongs to no arm, so it collides with nothing."""
    scene = load_scene("baxter")
    ph = PhysicsModel(scene)
    assert ph.model.nv == scene.n_active
    assert (ph.model.mesh_vertnum > 0).all()
    shared = ph.geom_arm < 0
    assert shared.any() and (ph.model.geom_contype[shared] == 0).all()
    data = ph.new_data()
    q = 0.5 * (scene.lower + scene.upper)
    ph.set_state(data, q)
    kin = scene.kinematics()
    kin.update(q)
    mj = np.array([data.xpos[b] for b in ph.task_bodies])
    np.testing.assert_allclose(mj, kin.task_positions(), atol=1e-9)
