"""The loop helpers of the runtime (:mod:`multiarm_sca.runtime.loop`): the joint-name map, the
command watchdog (a stale command ramps the arms to rest within the acceleration limits) and
the status handling."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from multiarm_sca.runtime import (
    CommandWatchdog,
    JointMap,
    JointMapError,
    JointState,
    SelfCollisionController,
    StatusHandler,
    StepResult,
    native_step,
    shipped_models,
)
from multiarm_sca.runtime import native as native_mod

DT = 0.002
#: a compiled extension built before the joint-command filter cannot run ``ctrl.filter``
#: (rebuild it: ``make``); without the compiled step the Python filter runs
OLD_NATIVE = native_step.step_available() and not hasattr(native_mod.module().Step, "filter")
needs_filter = pytest.mark.skipif(
    OLD_NATIVE, reason="the installed multiarm_sca_native predates the joint-command filter"
)


# --- JointMap ---------------------------------------------------------------------------------


def test_joint_map_round_trip_in_any_order_with_extra_joints(panda_pair):
    jmap = JointMap(panda_pair)
    assert jmap.robot_names[0] == "left_panda_joint1" and jmap.n == 14
    rng = np.random.default_rng(0)
    order = rng.permutation(14)
    names = [jmap.robot_names[i] for i in order] + ["gripper_left", "gripper_right"]
    q = rng.uniform(panda_pair.lower, panda_pair.upper)
    pos = np.concatenate([q[order], [0.04, 0.02]])
    back = jmap.to_scene(JointState(names, pos))
    np.testing.assert_array_equal(back, q)
    cmd = jmap.to_robot(back)
    assert cmd.name == jmap.robot_names and cmd.mode == "velocity"
    np.testing.assert_array_equal(cmd.values, q)
    # the same layout again uses the cached index; a new layout is indexed anew
    np.testing.assert_array_equal(jmap.to_scene(JointState(names, pos)), q)
    rev = names[::-1]
    np.testing.assert_array_equal(jmap.to_scene(JointState(rev, pos[::-1])), q)
    assert jmap.robot_index("right_panda_joint1") == 7


def test_joint_map_explicit_names_and_mapping(panda_pair):
    names = [f"j{i}" for i in range(14)]
    jmap = JointMap(panda_pair, names=names)
    np.testing.assert_array_equal(
        jmap.values_to_scene(names[::-1], np.arange(14.0)), np.arange(14.0)[::-1]
    )
    part = JointMap(panda_pair, mapping={"left/panda_joint1": "shoulder_left"})
    assert part.robot_names[0] == "shoulder_left" and part.robot_names[1] == "left_panda_joint2"


def test_joint_map_errors_name_the_joints(panda_pair):
    jmap = JointMap(panda_pair)
    names = list(jmap.robot_names)
    with pytest.raises(JointMapError, match=r"lacks the scene joint.*right_panda_joint7"):
        jmap.to_scene(JointState(names[:-1], np.zeros(13)))
    with pytest.raises(KeyError):  # still a KeyError for code that caught that
        jmap.to_scene(JointState(names[:-1], np.zeros(13)))
    with pytest.raises(JointMapError, match="twice: left_panda_joint1"):
        jmap.to_scene(JointState([*names, "left_panda_joint1"], np.zeros(15)))
    with pytest.raises(JointMapError, match="13 positions for 14 joint names"):
        jmap.to_scene(JointState(names, np.zeros(13)))
    with pytest.raises(ValueError, match=r"distinct.*j0 given for several"):
        JointMap(panda_pair, names=["j0"] * 2 + [f"j{i}" for i in range(2, 14)])
    with pytest.raises(JointMapError, match="13 robot joint names for the scene's 14"):
        JointMap(panda_pair, names=names[:-1])
    with pytest.raises(JointMapError, match="does not have: left/elbow"):
        JointMap(panda_pair, mapping={"left/elbow": "x"})
    with pytest.raises(JointMapError, match="distinct"):
        JointMap(panda_pair, mapping={"left/panda_joint1": "left_panda_joint2"})
    with pytest.raises(JointMapError, match="unknown joint 'elbow'"):
        jmap.robot_index("elbow")
    with pytest.raises(JointMapError, match="3 values for the scene's 14"):
        jmap.to_robot(np.zeros(3))
    with pytest.raises(JointMapError, match="3 values for the scene's 14"):
        jmap.from_robot_order(np.zeros(3))


# --- StatusHandler ----------------------------------------------------------------------------


def _res(status: str, qdot) -> StepResult:
    return StepResult(qdot=np.asarray(qdot, dtype=float), status=status, gamma=np.array([2.0]))


def test_status_handler_sends_solved_and_fallback_and_stops_for_the_rest(caplog):
    h = StatusHandler(3, warn_interval=1.0)
    v = np.array([0.1, -0.2, 0.3])
    with caplog.at_level(logging.WARNING, logger="multiarm_sca.runtime.loop"):
        np.testing.assert_array_equal(h.handle(_res("solved", v), now=0.0), v)
        assert caplog.records == []  # a solved step is not logged
        np.testing.assert_array_equal(h.handle(_res("fallback", v), now=0.0), v)
        np.testing.assert_array_equal(h.handle(_res("colliding", v), now=0.0), v)
        np.testing.assert_array_equal(h.handle(_res("zero", v), now=0.0), 0.0)
        np.testing.assert_array_equal(h.handle(_res("other", v), now=0.0), 0.0)
        np.testing.assert_array_equal(h.handle(_res("solved", [np.nan, 0, 0]), now=0.0), 0.0)
        np.testing.assert_array_equal(h.handle(_res("solved", [0.1, 0.2]), now=0.0), 0.0)
    assert h.counts == {"solved": 3, "fallback": 1, "colliding": 1, "zero": 1, "other": 1}
    assert h.sent == 3
    text = [r.getMessage() for r in caplog.records]
    assert any("fallback" in t and "sending its velocity" in t for t in text)
    assert any("status zero" in t and "sending zero velocity" in t for t in text)
    assert any("colliding" in t and "pushes the arms apart" in t for t in text)
    assert any("status other" in t for t in text)
    assert sum("unusable velocity" in t for t in text) == 1  # rate-limited: 2 events, 1 line
    assert h.summary() == "colliding 1, fallback 1, other 1, solved 3, zero 1"


def test_status_handler_rate_limits_warnings_with_counts(caplog):
    h = StatusHandler(2, warn_interval=1.0)
    with caplog.at_level(logging.WARNING, logger="multiarm_sca.runtime.loop"):
        for k in range(1000):  # 2 s at 500 Hz
            h.handle(_res("fallback", [0.0, 0.0]), now=k * DT)
            h.handle(_res("zero", [0.0, 0.0]), now=k * DT)
    lines = [r.getMessage() for r in caplog.records]
    fallback = [t for t in lines if "fallback" in t]
    zero = [t for t in lines if "status zero" in t]
    assert len(fallback) == 2 and len(zero) == 2  # at t = 0 and t = 1 s
    assert "[1 since the last such warning, 1 in all]" in fallback[0]
    assert "[500 since the last such warning, 501 in all]" in fallback[1]
    assert h.counts == {"fallback": 1000, "zero": 1000}
    every = StatusHandler(2, warn_interval=0.0)
    with caplog.at_level(logging.WARNING, logger="multiarm_sca.runtime.loop"):
        caplog.clear()
        for _ in range(5):
            every.handle(_res("zero", [0.0, 0.0]), now=0.0)
    assert len(caplog.records) == 5


def test_status_handler_failed_steps_stop_the_loop_after_max_errors():
    h = StatusHandler(2, max_errors=3)
    np.testing.assert_array_equal(h.failed(ValueError("q not finite"), now=0.0), 0.0)
    h.handle(_res("solved", [0.1, 0.1]), now=0.0)  # a good step resets the run of failures
    h.failed(ValueError("q not finite"), now=0.0)
    h.failed(ValueError("q not finite"), now=0.0)
    with pytest.raises(RuntimeError, match="3 consecutive failed steps: q not finite"):
        h.failed(ValueError("q not finite"), now=0.0)
    assert h.counts["error"] == 4 and h.counts["solved"] == 1
    with pytest.raises(ValueError, match="n_active"):
        StatusHandler(0)
    with pytest.raises(ValueError, match="warn_interval"):
        StatusHandler(2, warn_interval=-1.0)
    with pytest.raises(ValueError, match="max_errors"):
        StatusHandler(2, max_errors=0)


# --- CommandWatchdog --------------------------------------------------------------------------


def test_watchdog_freshness_and_bad_input(caplog):
    with pytest.raises(ValueError, match="max_age"):
        CommandWatchdog(0.0)
    with pytest.raises(ValueError, match="max_age"):
        CommandWatchdog(float("nan"))
    wd = CommandWatchdog(0.1)
    with pytest.raises(ValueError, match="time stamp must be finite"):
        wd.command(float("inf"))
    assert not wd.fresh(0.0) and wd.stopping  # no command yet
    assert wd.stops == 1 and wd.age(0.0) == np.inf
    with caplog.at_level(logging.INFO, logger="multiarm_sca.runtime.loop"):
        wd.command(1.0)
        assert wd.fresh(1.05) and not wd.stopping
        wd.command(0.5)  # out of order: does not make the command younger
        assert wd.fresh(1.09) and not wd.fresh(1.2)
        assert wd.stopping and wd.stops == 2
        assert not wd.fresh(1.3) and wd.stops == 2  # one stop, logged once
    text = [r.getMessage() for r in caplog.records]
    assert sum("stopping within the acceleration limits" in t for t in text) == 1
    assert any("command resumed" in t for t in text)


@pytest.fixture(scope="module")
def panda_ctrl(panda_pair):
    return SelfCollisionController(panda_pair, shipped_models(panda_pair), dt=DT)


def _start(scene) -> np.ndarray:
    q = scene.home.copy()
    q[0] += 0.6
    q[7] += 0.6  # the hands apart (as examples/control_loop.py starts)
    return q


@needs_filter
def test_watchdog_stale_command_ramps_to_rest_within_the_acceleration_limits(
    panda_pair, panda_ctrl
):
    """A joint command at speed, then no new command: after ``max_age`` the watchdog's stop
    takes over and the velocity decays to zero with every period's change within the scene's
    acceleration limits (no jump), the arms stay inside their limits; a fresh command
    resumes."""
    scene, ctrl = panda_pair, panda_ctrl
    ctrl.reset()
    accel = scene.acceleration_limit
    wd = CommandWatchdog(max_age=0.1)
    q = _start(scene)
    qdot_des = np.zeros(scene.n_active)
    qdot_des[[1, 3, 8, 10]] = [0.4, -0.3, 0.4, -0.3]  # shoulders and elbows, away from each other
    prev = np.zeros(scene.n_active)
    sent: list[np.ndarray] = []
    stopping: list[bool] = []
    t = 0.0
    for k in range(400):
        if k < 100:
            wd.command(t)  # commands for 0.2 s, then none
        if wd.fresh(t):
            res = ctrl.filter(q, qdot_des)
        else:
            res = wd.stop(ctrl, q)
        assert str(res.status) in ("solved", "fallback") and res.limits_relaxed == ""
        qdot = res.qdot
        assert np.all(np.abs(qdot - prev) <= accel * DT * (1 + 1e-6) + 1e-9), k
        sent.append(qdot.copy())
        stopping.append(wd.stopping)
        prev = qdot
        q = q + DT * qdot
        t += DT
    sent_a = np.array(sent)
    first_stop = stopping.index(True)
    # followed the command until it was max_age old (0.2 s + 0.1 s), then stopped
    assert abs(first_stop * DT - 0.3) <= 2 * DT
    assert not any(stopping[:first_stop]) and all(stopping[first_stop:])
    speed_before = np.abs(sent_a[first_stop - 1]).max()
    assert speed_before > 0.2  # it was moving
    # decays: never faster than before, down to rest, and stays there
    speed = np.abs(sent_a[first_stop:]).max(axis=1)
    assert np.all(np.diff(speed) <= 1e-9)
    assert speed[-1] <= 1e-9 and wd.at_rest
    # the fastest decay the limits allow takes at least speed / a
    t_rest = (np.argmax(speed <= 1e-9)) * DT
    assert t_rest >= float(np.min(speed_before / accel[[1, 3, 8, 10]])) - 2 * DT
    assert np.all((q >= scene.lower) & (q <= scene.upper))
    # a fresh command resumes, again within the limits
    wd.command(t)
    assert wd.fresh(t) and not wd.stopping
    res = ctrl.filter(q, qdot_des)
    assert np.abs(res.qdot).max() > 0.0
    assert np.all(np.abs(res.qdot - prev) <= accel * DT * (1 + 1e-6) + 1e-9)
