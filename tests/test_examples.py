"""``examples/control_loop.py`` as a test: a few hundred fixed-rate periods against its
simulated robot (joints in another order, extra joints, encoder noise), checked against the
exact meshes."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from multiarm_sca.runtime import native as native_mod
from multiarm_sca.runtime import native_step

pytest.importorskip("loop_rate_limiters", reason="the examples extra is not installed")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
STEPS = 300
#: a compiled extension built before the joint-command filter cannot run ``ctrl.filter``
#: (rebuild it: ``make``); without the compiled step the Python filter runs
OLD_NATIVE = native_step.step_available() and not hasattr(native_mod.module().Step, "filter")
needs_filter = pytest.mark.skipif(
    OLD_NATIVE, reason="the installed multiarm_sca_native predates the joint-command filter"
)


def _example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def loop_module():
    return _example("control_loop")


def _hand_error(scene, q, targets) -> float:
    kin = scene.kinematics()
    kin.update(q)
    return float(np.linalg.norm(kin.task_positions() - targets, axis=1).max())


@pytest.mark.parametrize("mode", ["velocity", "position"])
def test_control_loop_runs_at_a_fixed_rate_and_stays_collision_free(loop_module, mode):
    from multiarm_sca.sampling import CollisionLabeller

    loop, robot = loop_module.build("panda-pair", dt=0.002, mode=mode)
    scene = loop.scene
    q0 = robot.scene_q()
    kin = scene.kinematics()
    kin.update(q0)
    targets = kin.task_positions()[::-1].copy()  # the swap task's goals
    extra = [i for i, n in enumerate(robot.names) if n not in loop.map.robot_names]
    report = loop.run(robot, STEPS, realtime=True)
    assert report.steps == STEPS and report.errors == 0
    assert sum(report.statuses.values()) == STEPS
    assert set(report.statuses) <= {"solved", "fallback", "zero"}
    assert report.min_gamma > 1.0
    visited = np.array(report.q)
    # the loop read the robot in its own joint order: the first reading is the start
    np.testing.assert_allclose(visited[0], q0)
    # the hands moved towards their goals, the joints the scene does not control did not move
    assert _hand_error(scene, robot.scene_q(), targets) < _hand_error(scene, q0, targets) - 0.05
    assert np.all(robot.q[extra] == 0.0)
    assert np.all((robot.scene_q() >= scene.lower) & (robot.scene_q() <= scene.upper))
    assert (CollisionLabeller(scene).label(visited) == 1).all()


def test_control_loop_survives_readings_past_a_limit_and_bad_readings(loop_module):
    """A joint held at its URDF limit with encoder noise: readings slightly outside the limit
    either come back clamped or as a failed step with zero velocity; the loop goes on. A NaN
    reading gives zero velocity; ``max_errors`` of them in a row stop the loop."""
    loop, robot = loop_module.build("panda-pair", dt=0.002, noise=1e-4, seed=1)
    scene = loop.scene
    j = scene.joint_names.index("left/panda_joint4")
    robot.q[robot._scene_index[j]] = scene.upper[j]  # at the limit: half the readings past it
    for _ in range(50):
        cmd = loop.cycle(robot.read())
        assert np.all(np.isfinite(cmd.values)) and cmd.mode == "velocity"
        robot.write(cmd)
    rep = loop.report
    assert rep.steps == 50 and rep.errors + sum(rep.statuses.values()) == 50
    # a failed step commands zero velocity
    bad = robot.read()
    bad.position[robot._scene_index[0]] = np.nan
    cmd = loop.cycle(bad)
    np.testing.assert_array_equal(cmd.values, 0.0)
    with pytest.raises(RuntimeError, match="consecutive failed steps"):
        for _ in range(loop.max_errors):
            loop.cycle(bad)


def test_joint_map_reorders_and_ignores_extra_joints(loop_module, panda_pair):
    jmap = loop_module.JointMap(panda_pair)
    names = [*reversed(jmap.robot_names), "gripper"]
    pos = np.concatenate([np.arange(14.0)[::-1], [7.0]])
    q = jmap.to_scene(loop_module.JointState(names, pos))
    np.testing.assert_array_equal(q, np.arange(14.0))
    cmd = jmap.to_robot(q)
    assert cmd.name == jmap.robot_names and cmd.name[0] == "left_panda_joint1"
    with pytest.raises(KeyError, match="lacks the scene joint"):
        jmap.to_scene(loop_module.JointState(names[1:], pos[1:]))


@pytest.mark.parametrize(
    ("status", "sent"), [("solved", True), ("fallback", True), ("zero", False), ("other", False)]
)
def test_control_loop_sends_velocities_only_for_solved_and_fallback(loop_module, status, sent):
    """Every status is handled: solved and fallback velocities are sent, anything else (also a
    status the loop does not know) stops the robot."""
    from multiarm_sca.runtime import StepResult

    loop, robot = loop_module.build("panda-pair")
    qdot = np.full(loop.scene.n_active, 0.01)

    def step(q, xdot):
        return StepResult(qdot=qdot, status=status, gamma=np.array([3.0]))

    loop.controller.step = step
    cmd = loop.cycle(robot.read())
    np.testing.assert_array_equal(cmd.values, qdot if sent else 0.0)
    assert loop.report.statuses[status] == 1


def test_control_loop_help_runs():
    import subprocess

    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "control_loop.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "--command-timeout" in out.stdout and "--stall-after" in out.stdout


@needs_filter
def test_control_loop_ramps_to_rest_when_the_commands_stop(loop_module):
    """The task stops giving commands after 100 periods: the loop follows the last one for
    ``command_timeout`` (0.1 s), then the watchdog's stop ramps the arms to rest within the
    acceleration limits; a new command resumes."""
    loop, robot = loop_module.build("panda-pair", dt=0.002, stall_after=100)
    scene, dt = loop.scene, loop.dt
    accel = scene.acceleration_limit
    prev = np.zeros(scene.n_active)
    sent = []
    for k in range(300):
        cmd = loop.cycle(robot.read())
        assert np.all(np.abs(cmd.values - prev) <= accel * dt * (1 + 1e-6) + 1e-9), k
        prev = cmd.values
        sent.append(cmd.values)
        robot.write(cmd)
    speed = np.abs(np.array(sent)).max(axis=1)
    assert speed[120] > 0.05  # still following the last command 0.04 s after it
    assert loop.watchdog.stopping and loop.watchdog.stops == 1 and loop.watchdog.at_rest
    assert speed[-1] <= 1e-9
    assert set(loop.report.statuses) <= {"solved", "fallback"} and loop.report.errors == 0
    assert (np.array(loop.report.q) >= scene.lower).all()
    assert (np.array(loop.report.q) <= scene.upper).all()
    # the source publishes again: the loop resumes
    loop.task = loop_module.swap_task(scene, robot.scene_q())
    cmd = loop.cycle(robot.read())
    assert not loop.watchdog.stopping and np.abs(cmd.values).max() > 0.0
