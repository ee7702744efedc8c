"""A ROS 2 node around the self-collision controller (a documented example; ROS is not a
dependency of multiarm-sca and this file is not run by the tests).

It subscribes to ``/joint_states`` (``sensor_msgs/msg/JointState``: names and positions in the
driver's order, possibly with gripper joints), runs one controller step per timer period with
the desired hand velocities of ``/hand_velocities`` (``std_msgs/msg/Float64MultiArray``,
``n_arms × 3`` values [m/s], world frame; zero until the first message), and publishes joint
velocities on ``/velocity_controller/commands`` (``std_msgs/msg/Float64MultiArray``, the input
of ros2_control's ``forward_command_controller`` for velocity interfaces) in the order of the
parameter ``command_joints`` (default: the scene's joints, named ``arm_joint``).

The status handling is that of ``examples/control_loop.py``: velocities of ``solved`` and
``fallback`` steps are sent, anything else (another status, a step that raised for a bad
reading, no joint state for longer than ``stale_after`` seconds) sends zeros.

Run it (in a sourced ROS 2 workspace, with ``pip install multiarm-sca`` in the same Python)::

    python examples/ros2_node.py --ros-args -p scene:=panda-pair -p rate:=500.0

Parameters: ``scene`` (built-in name or TOML), ``model`` (files, one per arm pair; default:
the scene's shipped models), ``rate`` [Hz], ``stale_after`` [s], ``command_joints``.
"""

from __future__ import annotations

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from multiarm_sca.runtime import SelfCollisionController, load_model, shipped_models
from multiarm_sca.scene import JointVectorError, load_scene

SEND_STATUSES = ("solved", "fallback")


class SelfCollisionNode(Node):
    """Joint states in, joint velocities out, one controller step per period."""

    def __init__(self) -> None:
        super().__init__("multiarm_sca")
        scene_name = self.declare_parameter("scene", "panda-pair").value
        model_files = self.declare_parameter("model", [""]).value
        rate = float(self.declare_parameter("rate", 500.0).value)
        self.stale_after = float(self.declare_parameter("stale_after", 0.05).value)
        self.scene = scene = load_scene(scene_name)
        files = [f for f in model_files if f]
        models = [load_model(f, scene) for f in files] if files else shipped_models(scene)
        self.dt = 1.0 / rate
        self.controller = SelfCollisionController(scene, models, dt=self.dt)
        default_names = [n.replace("/", "_") for n in scene.joint_names]
        self.names = list(self.declare_parameter("command_joints", default_names).value)
        if len(self.names) != scene.n_active:
            raise ValueError(f"command_joints needs {scene.n_active} names")
        self.q: np.ndarray | None = None
        self.q_time = None
        self.layout: tuple[str, ...] | None = None
        self.index = np.zeros(scene.n_active, dtype=np.intp)
        self.xdot = np.zeros((len(scene.arms), 3))
        self.zero = np.zeros(scene.n_active)
        self.create_subscription(JointState, "/joint_states", self.on_joint_state, 10)
        self.create_subscription(Float64MultiArray, "/hand_velocities", self.on_task, 10)
        self.pub = self.create_publisher(Float64MultiArray, "/velocity_controller/commands", 10)
        self.create_timer(self.dt, self.on_timer)

    def on_joint_state(self, msg: JointState) -> None:
        """Keep the latest measured q in scene order (the name index is rebuilt only when the
        driver's name list changes)."""
        layout = tuple(msg.name)
        if layout != self.layout:
            where = {n: i for i, n in enumerate(layout)}
            missing = [n for n in self.names if n not in where]
            if missing:
                self.get_logger().error(f"joint_states lacks {', '.join(missing)}")
                return
            self.index = np.array([where[n] for n in self.names], dtype=np.intp)
            self.layout = layout
        self.q = np.asarray(msg.position, dtype=float)[self.index]
        self.q_time = self.get_clock().now()

    def on_task(self, msg: Float64MultiArray) -> None:
        data = np.asarray(msg.data, dtype=float)
        if data.size != self.xdot.size or not np.all(np.isfinite(data)):
            self.get_logger().warning(f"hand_velocities needs {self.xdot.size} finite values")
            return
        self.xdot = data.reshape(self.xdot.shape)

    def on_timer(self) -> None:
        qdot = self.zero
        now = self.get_clock().now()
        fresh = (
            self.q_time is not None and (now - self.q_time).nanoseconds * 1e-9 < self.stale_after
        )
        if self.q is not None and fresh:
            try:
                res = self.controller.step(self.q, self.xdot)
            except JointVectorError as exc:  # a reading that is not finite or has the wrong size
                self.get_logger().warning(f"step failed, zero velocity: {exc}")
            else:
                if str(res.status) in SEND_STATUSES and np.all(np.isfinite(res.qdot)):
                    qdot = res.qdot
                else:
                    self.get_logger().warning(f"status {res.status}, zero velocity")
        self.pub.publish(Float64MultiArray(data=qdot.tolist()))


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
