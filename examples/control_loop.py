"""A complete fixed-rate control loop around the self-collision controller.

What a robot integration does every period, with a simulated robot in place of the hardware:

1. read the measured joint state, a ``JointState``-style message (joint names and positions in
   the robot's order, possibly with joints the scene does not control, e.g. grippers);
2. map it to the scene's joint order (:class:`JointMap`);
3. compute the desired task velocities (here: a linear DS that swaps the two hands, the
   adversarial case in which the self-collision constraint is active);
4. run :meth:`SelfCollisionController.step` and act on its status: ``solved`` and
   ``fallback`` velocities are sent (both are inside the velocity box and come from a checked
   solver status); any other status, a status this loop does not know, and a step that raised
   (a measured q that is not finite or has the wrong shape) send zero velocity, a safe stop
   for a velocity-controlled robot. After ``max_errors`` consecutive failed steps the loop
   stops;
5. send the command in the robot's joint names: the joint velocities themselves
   (``mode="velocity"``) or, for a position-controlled robot, the position one period ahead,
   ``q_cmd = q_measured + dt * qdot`` (``mode="position"``);
6. sleep until the next period (``loop_rate_limiters.RateLimiter``).

Run it::

    python examples/control_loop.py --steps 1000          # panda-pair, shipped model, 500 Hz

It needs the runtime install and ``loop-rate-limiters`` (``pip install
'multiarm-sca[examples]'``). ``tests/test_examples.py`` runs it for a few hundred steps and
checks the trajectory against the exact meshes.
"""

from __future__ import annotations

import argparse
import logging
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from multiarm_sca.runtime import SelfCollisionController, load_model, shipped_models
from multiarm_sca.runtime.ds import LinearDS, TargetTrajectory
from multiarm_sca.scene import JointVectorError, Scene, load_scene

log = logging.getLogger("multiarm_sca.examples.control_loop")

#: statuses whose velocity is sent to the robot; everything else stops it
SEND_STATUSES = ("solved", "fallback")


@dataclass
class JointState:
    """A measured joint state as a robot driver publishes it (like ROS ``sensor_msgs/JointState``).

    Attributes:
        name: joint names, the driver's order.
        position: positions [rad or m], same order.
        stamp: time [s].
    """

    name: list[str]
    position: np.ndarray
    stamp: float = 0.0


@dataclass
class JointCommand:
    """A command in the robot's joint names: velocities [rad/s] or positions [rad]."""

    name: list[str]
    values: np.ndarray
    mode: str = "velocity"


def ros_style_name(scene_name: str) -> str:
    """``left/panda_joint1`` -> ``left_panda_joint1``, the usual prefixing of joint names of
    several robots in one ROS description."""
    return scene_name.replace("/", "_")


class JointMap:
    """Maps between a robot's joint names and the scene order.

    Args:
        scene: the scene (its ``joint_names`` are ``arm/joint``).
        robot_name: the robot's name of each scene joint (default :func:`ros_style_name`);
            or pass ``names`` to give them explicitly, scene order.

    Messages may list the joints in any order and contain joints the scene does not control;
    the index of a message layout is computed once and reused while the layout stays the same.
    """

    def __init__(
        self,
        scene: Scene,
        robot_name: Callable[[str], str] = ros_style_name,
        names: Sequence[str] | None = None,
    ):
        self.scene_names = list(scene.joint_names)
        self.robot_names = (
            list(names) if names is not None else [robot_name(n) for n in self.scene_names]
        )
        if len(self.robot_names) != len(self.scene_names) or len(set(self.robot_names)) != len(
            self.robot_names
        ):
            raise ValueError("the robot joint names must be distinct, one per scene joint")
        self._layout: tuple[str, ...] | None = None
        self._index = np.zeros(len(self.scene_names), dtype=np.intp)

    def index(self, names: Sequence[str]) -> np.ndarray:
        """Positions in a message with joint ``names`` of the scene joints, scene order."""
        layout = tuple(names)
        if layout != self._layout:
            where = {n: i for i, n in enumerate(layout)}
            missing = [r for r in self.robot_names if r not in where]
            if missing:
                raise KeyError(f"joint state lacks the scene joint(s) {', '.join(missing)}")
            self._index = np.array([where[r] for r in self.robot_names], dtype=np.intp)
            self._layout = layout
        return self._index

    def to_scene(self, msg: JointState) -> np.ndarray:
        """q in scene order (n_active,) from a message."""
        return np.asarray(msg.position, dtype=float)[self.index(msg.name)]

    def to_robot(self, values: np.ndarray, mode: str = "velocity") -> JointCommand:
        """A command in the robot's names from values in scene order."""
        return JointCommand(list(self.robot_names), np.array(values, dtype=float), mode)


class SimulatedRobot:
    """A stand-in for a robot driver: joints in its own order, extra joints, encoder noise.

    It integrates velocity commands (or moves to position commands) over each period, clipped
    to the URDF limits, and publishes the positions with uniform noise of ``noise`` rad (which
    can put a reading just outside a limit, as a real encoder can).
    """

    def __init__(
        self,
        scene: Scene,
        q0: np.ndarray,
        dt: float,
        names: Sequence[str],
        extra: Sequence[str] = ("gripper_left_joint", "gripper_right_joint"),
        noise: float = 0.0,
        seed: int = 0,
    ):
        rng = np.random.default_rng(seed)
        self.rng = rng
        self.dt = dt
        self.noise = noise
        self.lower, self.upper = scene.lower, scene.upper
        order = list(names) + list(extra)
        rng.shuffle(order)
        self.names = order
        self._scene_index = np.array([order.index(n) for n in names], dtype=np.intp)
        self.q = np.zeros(len(order))
        self.q[self._scene_index] = q0
        self.t = 0.0

    def read(self) -> JointState:
        q = self.q.copy()
        if self.noise:
            q += self.rng.uniform(-self.noise, self.noise, size=q.shape)
        return JointState(list(self.names), q, self.t)

    def write(self, cmd: JointCommand) -> None:
        idx = np.array([self.names.index(n) for n in cmd.name], dtype=np.intp)
        if cmd.mode == "velocity":
            target = self.q[idx] + self.dt * cmd.values
        else:
            target = cmd.values
        self.q[idx] = np.clip(target, self.lower, self.upper)
        self.t += self.dt

    def scene_q(self) -> np.ndarray:
        """The true q in scene order (for checks)."""
        return self.q[self._scene_index].copy()


def swap_task(scene: Scene, q0: np.ndarray, gain: float = 2.0, max_speed: float = 0.3):
    """Desired task velocities that send each hand of a two-arm scene to the other's start
    position: ``xdot_des(q) -> (n_arms, 3)`` [m/s]."""
    kin = scene.kinematics()
    kin.update(q0)
    start = kin.task_positions().copy()
    targets = start[::-1]
    ds = [LinearDS(TargetTrajectory.constant(t), gain, max_speed) for t in targets]

    def xdot_des(q: np.ndarray) -> np.ndarray:
        kin.update(q)
        x = kin.task_positions()
        return np.stack([f(x[i]) for i, f in enumerate(ds)])

    return xdot_des


@dataclass
class LoopReport:
    """What a run of the loop did."""

    steps: int = 0
    statuses: Counter = field(default_factory=Counter)
    errors: int = 0
    min_gamma: float = np.inf
    q: list[np.ndarray] = field(default_factory=list)  # measured q, scene order, every step

    def summary(self) -> str:
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.statuses.items()))
        return (
            f"{self.steps} steps: {counts or 'no step'}; {self.errors} failed steps; "
            f"min Γ {self.min_gamma:.3f}"
        )


class ControlLoop:
    """One controller, one joint map, one task: :meth:`cycle` turns a measured joint state
    into a command; :meth:`run` does it at a fixed rate against a robot."""

    def __init__(
        self,
        scene: Scene,
        models,
        task: Callable[[np.ndarray], np.ndarray],
        joint_map: JointMap,
        dt: float = 0.002,
        mode: str = "velocity",
        max_errors: int = 10,
    ):
        if mode not in ("velocity", "position"):
            raise ValueError(f"mode must be 'velocity' or 'position', got {mode!r}")
        self.scene = scene
        self.controller = SelfCollisionController(scene, list(models), dt=dt)
        self.task = task
        self.map = joint_map
        self.dt = dt
        self.mode = mode
        self.max_errors = max_errors
        self.report = LoopReport()
        self._consecutive_errors = 0
        self._zero = np.zeros(scene.n_active)

    def cycle(self, msg: JointState) -> JointCommand:
        """The command for one measured joint state (never raises for a bad reading)."""
        rep = self.report
        rep.steps += 1
        q = self.map.to_scene(msg)
        rep.q.append(q)
        try:
            res = self.controller.step(q, self.task(q))
        except JointVectorError as exc:  # not finite or wrong shape: stop this period
            rep.errors += 1
            self._consecutive_errors += 1
            log.warning("step failed, sending zero velocity: %s", exc)
            if self._consecutive_errors >= self.max_errors:
                raise RuntimeError(f"{self.max_errors} consecutive failed steps: {exc}") from exc
            return self._command(q, self._zero)
        self._consecutive_errors = 0
        status = str(res.status)
        rep.statuses[status] += 1
        if res.gamma.size:
            rep.min_gamma = min(rep.min_gamma, float(res.gamma.min()))
        if status in SEND_STATUSES and np.all(np.isfinite(res.qdot)):
            if status != "solved":
                log.debug("step %d: %s (%s)", rep.steps, status, res.solver)
            return self._command(q, res.qdot)
        log.warning("step %d: status %s, sending zero velocity", rep.steps, status)
        return self._command(q, self._zero)

    def _command(self, q: np.ndarray, qdot: np.ndarray) -> JointCommand:
        if self.mode == "velocity":
            return self.map.to_robot(qdot, "velocity")
        target = np.clip(q + self.dt * qdot, self.scene.lower, self.scene.upper)
        return self.map.to_robot(target, "position")

    def run(self, robot, steps: int, realtime: bool = True) -> LoopReport:
        """``steps`` periods against ``robot`` (``read() -> JointState``, ``write(cmd)``), at
        1/dt Hz with ``realtime`` (else as fast as possible)."""
        rate = None
        if realtime:
            from loop_rate_limiters import RateLimiter

            rate = RateLimiter(frequency=1.0 / self.dt, name="control loop", warn=False)
        for _ in range(steps):
            robot.write(self.cycle(robot.read()))
            if rate is not None:
                rate.sleep()
        return self.report


def reaching_start(scene: Scene, models, turn: float = 0.6) -> np.ndarray:
    """A start away from the other arms: the scene's home posture with the first joint of
    every arm turned by ``turn`` rad (at home the two Panda hands of panda-pair touch).

    Raises:
        ValueError: a model does not call it free (Γ ≤ 1).
    """
    q0 = scene.home.copy()
    for arm in scene.arms:
        first = np.arange(scene.n_active)[arm.index][0]
        q0[first] = np.clip(q0[first] + turn, scene.lower[first], scene.upper[first])
    gammas = [m.gamma(q0) for m in models]
    if min(gammas) <= 1.0:
        raise ValueError(f"the start configuration is not free (Γ = {min(gammas):.3f})")
    return q0


def build(
    scene_name: str = "panda-pair",
    model: str | None = None,
    dt: float = 0.002,
    mode: str = "velocity",
    noise: float = 0.0,
    seed: int = 0,
) -> tuple[ControlLoop, SimulatedRobot]:
    """The loop and a simulated robot at :func:`reaching_start`."""
    scene = load_scene(scene_name)
    models = [load_model(model, scene)] if model else shipped_models(scene)
    q0 = reaching_start(scene, models)
    jmap = JointMap(scene)
    robot = SimulatedRobot(scene, q0, dt, jmap.robot_names, noise=noise, seed=seed)
    loop = ControlLoop(scene, models, swap_task(scene, q0), jmap, dt=dt, mode=mode)
    return loop, robot


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="panda-pair")
    p.add_argument("--model", help="model file (default: the shipped models of the scene)")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
    p.add_argument("--mode", choices=("velocity", "position"), default="velocity")
    p.add_argument("--noise", type=float, default=0.0, help="encoder noise [rad]")
    p.add_argument("--fast", action="store_true", help="do not sleep between periods")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    loop, robot = build(args.scene, args.model, args.dt, args.mode, args.noise)
    report = loop.run(robot, args.steps, realtime=not args.fast)
    print(report.summary())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
