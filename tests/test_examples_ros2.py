"""``examples/ros2_node.py`` without ROS: the node is imported against stand-ins of ``rclpy``
and the message modules (subscriptions, publisher, timer, parameters and clock recorded by the
stand-in ``Node``), and its callbacks are driven by hand: twists per arm with the frame check,
joint commands (names or array) through the filter, and the watchdog's ramp to rest when the
commands stop."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path
from types import SimpleNamespace
from typing import ClassVar

import numpy as np
import pytest

from multiarm_sca.runtime import native as native_mod
from multiarm_sca.runtime import native_step

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
DT = 0.002
#: a compiled extension built before the joint-command filter cannot run ``ctrl.filter``
#: (rebuild it: ``make``); without the compiled step the Python filter runs
OLD_NATIVE = native_step.step_available() and not hasattr(native_mod.module().Step, "filter")
needs_filter = pytest.mark.skipif(
    OLD_NATIVE, reason="the installed multiarm_sca_native predates the joint-command filter"
)


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self):
        return SimpleNamespace(nanoseconds=round(self.t * 1e9))


class _Logger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def _log(self, level: str, msg: str, **_: object) -> None:
        self.lines.append((level, msg))

    def info(self, msg, **kw):
        self._log("info", msg, **kw)

    def warning(self, msg, **kw):
        self._log("warning", msg, **kw)

    def error(self, msg, **kw):
        self._log("error", msg, **kw)


class _Publisher:
    def __init__(self) -> None:
        self.sent: list[np.ndarray] = []

    def publish(self, msg) -> None:
        self.sent.append(np.asarray(msg.data, dtype=float))


class _Node:
    """The part of ``rclpy.node.Node`` the example uses."""

    parameters: ClassVar[dict] = {}

    def __init__(self, name: str) -> None:
        self.name = name
        self.subs: dict[str, tuple[type, object]] = {}
        self.pubs: dict[str, _Publisher] = {}
        self.timers: list[tuple[float, object]] = []
        self.clock = _Clock()
        self.logger = _Logger()

    def declare_parameter(self, name, default):
        return SimpleNamespace(value=self.parameters.get(name, default))

    def create_subscription(self, msg_type, topic, callback, qos):
        self.subs[topic] = (msg_type, callback)

    def create_publisher(self, msg_type, topic, qos):
        self.pubs[topic] = pub = _Publisher()
        return pub

    def create_timer(self, period, callback):
        self.timers.append((period, callback))

    def get_clock(self):
        return self.clock

    def get_logger(self):
        return self.logger

    def destroy_node(self) -> None:
        pass


def _msg_class(cls_name: str, **defaults):
    def init(self, **kw):
        for k, v in defaults.items():
            setattr(self, k, v() if callable(v) else v)
        for k, v in kw.items():
            setattr(self, k, v)

    return type(cls_name, (), {"__init__": init})


def _header(t: float = 0.0, frame: str = ""):
    sec = int(t)
    return SimpleNamespace(
        stamp=SimpleNamespace(sec=sec, nanosec=round((t - sec) * 1e9)), frame_id=frame
    )


@pytest.fixture
def ros2(monkeypatch):
    """The example module, imported against the stand-ins."""
    rclpy = types.ModuleType("rclpy")
    rclpy.init = lambda: None
    rclpy.spin = lambda node: None
    rclpy.shutdown = lambda: None
    node = types.ModuleType("rclpy.node")
    node.Node = _Node
    rclpy.node = node
    sensor, std, geometry = (types.ModuleType(n) for n in ("sensor_msgs", "std_msgs", "geo"))
    sensor_msg = types.ModuleType("sensor_msgs.msg")
    sensor_msg.JointState = _msg_class(
        "JointState", header=_header, name=list, position=list, velocity=list
    )
    std_msg = types.ModuleType("std_msgs.msg")
    std_msg.Float64MultiArray = _msg_class("Float64MultiArray", data=list)
    geo_msg = types.ModuleType("geometry_msgs.msg")
    geo_msg.TwistStamped = _msg_class("TwistStamped", header=_header, twist=None)
    for name, mod in {
        "rclpy": rclpy,
        "rclpy.node": node,
        "sensor_msgs": sensor,
        "sensor_msgs.msg": sensor_msg,
        "std_msgs": std,
        "std_msgs.msg": std_msg,
        "geometry_msgs": geometry,
        "geometry_msgs.msg": geo_msg,
    }.items():
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("example_ros2_node", EXAMPLES / "ros2_node.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(_Node, "parameters", {"rate": 1.0 / DT})
    return module


def _twist(t: float, v, frame: str = "world", ros2=None):
    msg = ros2.TwistStamped(header=_header(t, frame))
    msg.twist = SimpleNamespace(
        linear=SimpleNamespace(x=v[0], y=v[1], z=v[2]),
        angular=SimpleNamespace(x=0.0, y=0.0, z=0.0),
    )
    return msg


class _Robot:
    """Integrates the published velocities and publishes joint states (a gripper joint
    extra, the names in reverse order)."""

    def __init__(self, node, ros2, q0: np.ndarray) -> None:
        self.node, self.ros2, self.q = node, ros2, q0.copy()
        self.names = [*node.map.robot_names[::-1], "gripper"]

    def publish_state(self) -> None:
        pos = [*self.q[::-1].tolist(), 0.01]
        msg = self.ros2.JointState(name=self.names, position=pos)
        self.node.subs["/joint_states"][1](msg)

    def tick(self) -> np.ndarray:
        """One timer period: joint state in, command out, integrated."""
        self.publish_state()
        self.node.timers[0][1]()
        qdot = self.node.pubs["/velocity_controller/commands"].sent[-1]
        self.q = self.q + DT * qdot
        self.node.clock.t += DT
        return qdot


def _start(scene) -> np.ndarray:
    q = scene.home.copy()
    q[0] += 0.6
    q[7] += 0.6
    return q


def test_ros2_node_wires_its_topics(ros2):
    node = ros2.SelfCollisionNode()
    assert set(node.subs) == {
        "/joint_states",
        "/left/hand_twist",
        "/right/hand_twist",
        "/joint_command",
        "/joint_command_array",
    }
    assert node.subs["/left/hand_twist"][0] is sys.modules["geometry_msgs.msg"].TwistStamped
    assert list(node.pubs) == ["/velocity_controller/commands"]
    assert node.timers[0][0] == pytest.approx(DT)
    assert node.joint_watchdog.max_age == pytest.approx(0.1)  # command_timeout's default
    # no joint state yet: zeros
    node.timers[0][1]()
    np.testing.assert_array_equal(node.pubs["/velocity_controller/commands"].sent[-1], 0.0)


@needs_filter
def test_ros2_node_twists_per_arm_with_the_frame_checked_then_a_ramp_to_rest(ros2):
    node = ros2.SelfCollisionNode()
    scene = node.scene
    robot = _Robot(node, ros2, _start(scene))
    twist = {"left": _twist(0.0, [0.0, 0.05, 0.1], "base_link", ros2)}
    node.subs["/left/hand_twist"][1](twist["left"])  # wrong frame: refused
    assert node.mode is None
    assert any("expected 'world': refused" in m for _, m in node.logger.lines)
    accel = scene.acceleration_limit
    prev = np.zeros(scene.n_active)
    sent = []
    for k in range(250):
        t = node.clock.t
        if k < 100:  # both arms commanded for 0.2 s, stamped now
            node.subs["/left/hand_twist"][1](_twist(t, [0.0, 0.0, 0.1], ros2=ros2))
            node.subs["/right/hand_twist"][1](_twist(t, [0.0, 0.0, 0.1], ros2=ros2))
        qdot = robot.tick()
        assert np.all(np.abs(qdot - prev) <= accel * DT * (1 + 1e-6) + 1e-9), k
        sent.append(qdot)
        prev = qdot
    speed = np.abs(np.array(sent)).max(axis=1)
    assert node.mode == "task" and node.statuses.counts["solved"] > 0
    assert speed[99] > 1e-3  # moving while commanded
    assert all(wd.stopping for wd in node.arm_watchdogs) and speed[-1] <= 1e-9
    assert any("stopping within the acceleration limits" in m for _, m in node.logger.lines)


@needs_filter
def test_ros2_node_joint_commands_go_through_the_filter(ros2):
    node = ros2.SelfCollisionNode()
    scene = node.scene
    robot = _Robot(node, ros2, _start(scene))
    qdot_des = np.zeros(scene.n_active)
    qdot_des[[1, 8]] = 0.01  # small: within one period's acceleration, safe
    # by names, in another order than the scene's
    names = node.map.robot_names[::-1]
    msg = ros2.JointState(
        header=_header(node.clock.t), name=names, velocity=qdot_des[::-1].tolist()
    )
    node.subs["/joint_command"][1](msg)
    assert node.mode == "joint"
    np.testing.assert_allclose(robot.tick(), qdot_des, atol=1e-9)
    # as an array in command_joints order (no stamp: its arrival time)
    node.subs["/joint_command_array"][1](ros2.Float64MultiArray(data=(2 * qdot_des).tolist()))
    np.testing.assert_allclose(robot.tick(), 2 * qdot_des, atol=1e-9)
    # bad commands are refused with the reason; the last good one stays
    node.subs["/joint_command_array"][1](ros2.Float64MultiArray(data=[0.1, 0.2]))
    bad = ros2.JointState(header=_header(node.clock.t), name=names[1:], velocity=[0.0] * 13)
    node.subs["/joint_command"][1](bad)
    warnings = [m for level, m in node.logger.lines if level == "warning"]
    assert any("2 values for the scene's 14 joints" in m for m in warnings)
    assert any("lacks the scene joint" in m for m in warnings)
    np.testing.assert_allclose(node.qdot_des, 2 * qdot_des)
    # no new command: after command_timeout the filter's stop ramps the velocity to zero
    for _ in range(100):
        qdot = robot.tick()
    assert node.joint_watchdog.stopping
    np.testing.assert_allclose(qdot, 0.0, atol=1e-9)
