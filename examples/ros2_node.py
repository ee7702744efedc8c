"""A ROS 2 node around the self-collision controller (a documented example; ROS is not a
dependency of multiarm-sca; ``tests/test_examples_ros2.py`` runs its callbacks against
stand-ins of the ROS modules).

Inputs:

- ``/joint_states`` (``sensor_msgs/msg/JointState``): the measured positions, in the driver's
  order, possibly with gripper joints (:class:`~multiarm_sca.runtime.JointMap`).
- A task command per arm: ``/<arm>/hand_twist`` (``geometry_msgs/msg/TwistStamped``, e.g.
  ``/left/hand_twist``): the desired velocity of the arm's task frame [m/s, rad/s] in the
  frame of parameter ``frame`` (default ``world``, the scene's world frame); a message in
  another frame is refused with a warning. Without ``twist:=true`` the angular part is not
  tracked (the controller tracks linear velocities). Every arm needs its command: an arm that
  should stand still gets zero twists.
- A joint command: ``/joint_command`` (``sensor_msgs/msg/JointState``, its ``velocity`` field
  [rad/s], names as in ``/joint_states``) or ``/joint_command_array``
  (``std_msgs/msg/Float64MultiArray``, one velocity per joint in ``command_joints`` order). It
  goes through the controller's joint-command filter
  (:meth:`SelfCollisionController.filter`): returned unchanged where safe, else the closest
  safe velocity.

The latest kind of command received (task or joint) is followed. A command older than
``command_timeout`` seconds (default 0.1; the header stamp, or the arrival time for a message
without one) is replaced by a stop (:class:`~multiarm_sca.runtime.CommandWatchdog`): a zero
joint command through the filter, so the arms ramp to rest within the acceleration limits
instead of jumping to zero; a new command resumes.

Output: joint velocities on ``/velocity_controller/commands`` (``std_msgs/msg/Float64MultiArray``,
the input of ros2_control's ``forward_command_controller`` for velocity interfaces) in the
order of parameter ``command_joints`` (default: the scene's joints, named ``arm_joint``).

Statuses (:class:`~multiarm_sca.runtime.StatusHandler`): velocities of ``solved``,
``colliding`` and ``fallback`` steps are sent (the last two with a rate-limited warning);
anything else (another status, a step that raised for a bad reading) sends zeros with a
warning. Without a joint state for longer than ``stale_after`` seconds the node knows no q to
step from and sends zeros.

Run it (in a sourced ROS 2 workspace, with ``pip install 'multiarm-sca[robots]'`` in the same
Python for the built-in scenes)::

    python examples/ros2_node.py --ros-args -p scene:=panda-pair -p rate:=500.0

Parameters: ``scene`` (built-in name or TOML), ``model`` (files, one per arm pair; default:
the scene's shipped models), ``rate`` [Hz], ``stale_after`` [s], ``command_timeout`` [s],
``command_joints``, ``frame``, ``twist``.
"""

from __future__ import annotations

import numpy as np
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from multiarm_sca.runtime import (
    CommandWatchdog,
    ControllerError,
    JointMap,
    JointMapError,
    StatusHandler,
    load_model,
    safety_controller,
    shipped_models,
)
from multiarm_sca.scene import JointVectorError, load_scene


def _seconds(stamp) -> float:
    """A ``builtin_interfaces/Time`` in seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


class SelfCollisionNode(Node):
    """Joint states and commands in, joint velocities out, one controller step per period."""

    def __init__(self) -> None:
        super().__init__("multiarm_sca")
        scene_name = self.declare_parameter("scene", "panda-pair").value
        model_files = self.declare_parameter("model", [""]).value
        rate = float(self.declare_parameter("rate", 500.0).value)
        self.stale_after = float(self.declare_parameter("stale_after", 0.05).value)
        timeout = float(self.declare_parameter("command_timeout", 0.1).value)
        self.frame = str(self.declare_parameter("frame", "world").value)
        twist = bool(self.declare_parameter("twist", False).value)
        # the collision rows by name (multiarm_sca.runtime.safety): classifier, mix, near-field
        safety = str(self.declare_parameter("safety", "classifier").value)
        self.scene = scene = load_scene(scene_name)
        files = [f for f in model_files if f]
        models = [load_model(f, scene) for f in files] if files else shipped_models(scene)
        self.dt = 1.0 / rate
        self.controller = safety_controller(
            scene, safety, models if safety != "near-field" else [], dt=self.dt, twist=twist
        )
        default_names = JointMap(scene).robot_names
        names = list(self.declare_parameter("command_joints", default_names).value)
        self.map = JointMap(scene, names=names)
        log = self.get_logger()
        self.statuses = StatusHandler(scene.n_active, _Logger(log), clock=self._now)
        self.q: np.ndarray | None = None
        self.q_time: float | None = None
        self.arms = [arm.name for arm in scene.arms]
        self.xdot = np.zeros((len(self.arms), 6 if twist else 3))
        self.qdot_des = np.zeros(scene.n_active)
        self.arm_watchdogs = [CommandWatchdog(timeout, _Logger(log)) for _ in self.arms]
        self.joint_watchdog = CommandWatchdog(timeout, _Logger(log))
        self.mode: str | None = None  # "task" or "joint": the latest kind of command
        self.zero = np.zeros(scene.n_active)
        self.create_subscription(JointState, "/joint_states", self.on_joint_state, 10)
        for i, arm in enumerate(self.arms):
            self.create_subscription(
                TwistStamped, f"/{arm}/hand_twist", self._twist_callback(i), 10
            )
        self.create_subscription(JointState, "/joint_command", self.on_joint_command, 10)
        self.create_subscription(
            Float64MultiArray, "/joint_command_array", self.on_joint_command_array, 10
        )
        self.pub = self.create_publisher(Float64MultiArray, "/velocity_controller/commands", 10)
        self.create_timer(self.dt, self.on_timer)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _stamp(self, msg) -> float:
        """The header stamp [s], or the arrival time for an unset stamp."""
        t = _seconds(msg.header.stamp)
        return t if t > 0.0 else self._now()

    def on_joint_state(self, msg: JointState) -> None:
        """Keep the latest measured q in scene order."""
        try:
            self.q = self.map.to_scene(msg)
        except JointMapError as exc:
            self.get_logger().error(f"joint_states: {exc}", throttle_duration_sec=1.0)
            return
        self.q_time = self._now()

    def _twist_callback(self, i: int):
        def on_twist(msg: TwistStamped) -> None:
            self.on_twist(i, msg)

        return on_twist

    def on_twist(self, i: int, msg: TwistStamped) -> None:
        """The task command of arm ``i``: checked (frame, finite), then followed."""
        arm, log = self.arms[i], self.get_logger()
        if msg.header.frame_id != self.frame:
            log.warning(
                f"{arm}/hand_twist in frame {msg.header.frame_id!r}, expected {self.frame!r}: "
                "refused",
                throttle_duration_sec=1.0,
            )
            return
        lin, ang = msg.twist.linear, msg.twist.angular
        v = np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], dtype=float)
        if not np.all(np.isfinite(v)):
            log.warning(f"{arm}/hand_twist is not finite: refused", throttle_duration_sec=1.0)
            return
        self.xdot[i] = v[: self.xdot.shape[1]]
        self.arm_watchdogs[i].command(self._stamp(msg))
        self.mode = "task"

    def on_joint_command(self, msg: JointState) -> None:
        """A joint velocity command by joint names (its ``velocity`` field)."""
        try:
            qdot = self.map.values_to_scene(msg.name, msg.velocity, "velocities")
        except JointMapError as exc:
            self.get_logger().warning(f"joint_command: {exc}", throttle_duration_sec=1.0)
            return
        self._joint_command(qdot, self._stamp(msg), "joint_command")

    def on_joint_command_array(self, msg: Float64MultiArray) -> None:
        """A joint velocity command in ``command_joints`` order (no stamp: arrival time)."""
        try:
            qdot = self.map.from_robot_order(msg.data)
        except JointMapError as exc:
            self.get_logger().warning(f"joint_command_array: {exc}", throttle_duration_sec=1.0)
            return
        self._joint_command(qdot, self._now(), "joint_command_array")

    def _joint_command(self, qdot: np.ndarray, stamp: float, topic: str) -> None:
        if not np.all(np.isfinite(qdot)):
            self.get_logger().warning(f"{topic} is not finite: refused", throttle_duration_sec=1.0)
            return
        self.qdot_des[...] = qdot
        self.joint_watchdog.command(stamp)
        self.mode = "joint"

    def on_timer(self) -> None:
        now = self._now()
        qdot = self.zero
        fresh_q = self.q_time is not None and now - self.q_time < self.stale_after
        if self.q is not None and fresh_q:
            try:
                res = self._result(self.q, now)
            except (JointVectorError, ControllerError) as exc:  # a bad reading
                qdot = self.statuses.failed(exc, now)
            else:
                qdot = self.statuses.handle(res, now)
        self.pub.publish(Float64MultiArray(data=qdot.tolist()))

    def _result(self, q: np.ndarray, now: float):
        if self.mode == "joint":
            if self.joint_watchdog.fresh(now):
                return self.controller.filter(q, self.qdot_des)
            return self.joint_watchdog.stop(self.controller, q)
        if self.mode == "task":
            fresh = [wd.fresh(now) for wd in self.arm_watchdogs]  # each logs its own change
            if all(fresh):
                return self.controller.step(q, self.xdot)
            return self.arm_watchdogs[fresh.index(False)].stop(self.controller, q)
        return self.joint_watchdog.stop(self.controller, q)  # no command yet: hold still


class _Logger:
    """The node's logger behind the ``logging.Logger`` methods the loop helpers call."""

    def __init__(self, log) -> None:
        self._log = log

    def info(self, msg: str, *args: object) -> None:
        self._log.info(msg % args if args else msg)

    def warning(self, msg: str, *args: object) -> None:
        self._log.warning(msg % args if args else msg)


def main() -> None:
    rclpy.init()
    node = SelfCollisionNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.pub.publish(Float64MultiArray(data=node.zero.tolist()))  # stop on the way out
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
