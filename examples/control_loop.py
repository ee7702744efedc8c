"""A complete fixed-rate control loop around the self-collision controller.

What a robot integration does every period, with a simulated robot in place of the hardware,
with the loop helpers of :mod:`multiarm_sca.runtime.loop`:

1. read the measured joint state, a ``JointState``-style message (joint names and positions in
   the robot's order, possibly with joints the scene does not control, e.g. grippers);
2. map it to the scene's joint order (:class:`~multiarm_sca.runtime.JointMap`);
3. compute the desired task velocities (here: a linear DS that swaps the two hands, the
   adversarial case in which the self-collision constraint is active), or get none this
   period: the last command is followed while it is at most ``command_timeout`` old
   (:class:`~multiarm_sca.runtime.CommandWatchdog`), after that a zero joint command through
   :meth:`SelfCollisionController.filter` ramps the arms to rest within the acceleration
   limits, and a new command resumes;
4. run :meth:`SelfCollisionController.step` and act on its status
   (:class:`~multiarm_sca.runtime.StatusHandler`): ``solved``, ``colliding`` (solved in
   contact: it pushes the arms apart) and ``fallback`` velocities are sent (all inside the
   velocity box, from a checked solver status; the last two are logged, rate-limited); any
   other status, a status this loop does not know, and a step that raised (a measured q that
   is not finite or has the wrong shape) send zero velocity, a safe stop for a
   velocity-controlled robot. After ``max_errors`` consecutive failed steps the loop stops;
5. send the command in the robot's joint names: the joint velocities themselves
   (``mode="velocity"``) or, for a position-controlled robot, the position one period ahead,
   ``q_cmd = q_measured + dt * qdot`` (``mode="position"``);
6. sleep until the next period (``loop_rate_limiters.RateLimiter``).

Run it::

    python examples/control_loop.py --steps 1000          # panda-pair, shipped model, 500 Hz
    python examples/control_loop.py --stall-after 300     # the commands stop: a ramp to rest

It needs the runtime install, the robots of the built-in scenes and ``loop-rate-limiters``
(``pip install 'multiarm-sca[robots,examples]'``). ``tests/test_examples.py`` runs it for a
few hundred steps and checks the trajectory against the exact meshes.
"""

from __future__ import annotations

import argparse
import logging
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from multiarm_sca.runtime import (
    CommandWatchdog,
    JointCommand,
    JointMap,
    JointState,
    StatusHandler,
    load_model,
    safety_controller,
    shipped_models,
)
from multiarm_sca.runtime.ds import LinearDS, TargetTrajectory
from multiarm_sca.scene import JointVectorError, Scene, load_scene

log = logging.getLogger("multiarm_sca.examples.control_loop")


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


class LoopReport:
    """What a run of the loop did (the counts are those of the loop's :class:`StatusHandler`)."""

    def __init__(self, statuses: StatusHandler):
        self.handler = statuses
        self.steps = 0
        self.min_gamma = np.inf
        self.q: list[np.ndarray] = []  # measured q, scene order, every step

    @property
    def statuses(self) -> Counter:
        """Steps by status (the failed steps are :attr:`errors`)."""
        return Counter({k: v for k, v in self.handler.counts.items() if k != "error"})

    @property
    def errors(self) -> int:
        """Steps that raised (a reading that is not finite or has the wrong shape)."""
        return self.handler.counts["error"]

    def summary(self) -> str:
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.statuses.items()))
        return (
            f"{self.steps} steps: {counts or 'no step'}; {self.errors} failed steps; "
            f"min Γ {self.min_gamma:.3f}"
        )


class ControlLoop:
    """One controller, one joint map, one task: :meth:`cycle` turns a measured joint state
    into a command; :meth:`run` does it at a fixed rate against a robot.

    ``task(q)`` gives the desired task velocities for the measured q, or None when no new
    command came this period; the last command is followed while it is at most
    ``command_timeout`` seconds old (:class:`CommandWatchdog`, on the readings' time stamps),
    after that the arms ramp to rest within the acceleration limits until a new command comes.
    """

    def __init__(
        self,
        scene: Scene,
        models,
        task: Callable[[np.ndarray], np.ndarray | None],
        joint_map: JointMap,
        dt: float = 0.002,
        mode: str = "velocity",
        max_errors: int = 10,
        command_timeout: float = 0.1,
    ):
        if mode not in ("velocity", "position"):
            raise ValueError(f"mode must be 'velocity' or 'position', got {mode!r}")
        self.scene = scene
        # the safety preset of the models given: their Γ rows (classifier), or the near field
        self.controller = safety_controller(
            scene, "classifier" if models else "near-field", list(models), dt=dt
        )
        self.task = task
        self.map = joint_map
        self.dt = dt
        self.mode = mode
        self.max_errors = max_errors
        self.handler = StatusHandler(scene.n_active, log, max_errors=max_errors)
        self.watchdog = CommandWatchdog(command_timeout, log)
        self.report = LoopReport(self.handler)
        self._xdot: np.ndarray | None = None

    def cycle(self, msg: JointState) -> JointCommand:
        """The command for one measured joint state (never raises for a bad reading, unless
        ``max_errors`` of them come in a row)."""
        rep = self.report
        rep.steps += 1
        q = self.map.to_scene(msg)
        rep.q.append(q)
        try:
            res = self._result(q, msg.stamp)
        except JointVectorError as exc:  # not finite or wrong shape: stop this period
            return self._command(q, self.handler.failed(exc))
        if res.gamma.size:
            rep.min_gamma = min(rep.min_gamma, float(res.gamma.min()))
        return self._command(q, self.handler.handle(res))

    def _result(self, q: np.ndarray, stamp: float):
        xdot = self.task(q)
        if xdot is not None:
            self._xdot = xdot
            self.watchdog.command(stamp)
        if self._xdot is not None and self.watchdog.fresh(stamp):
            return self.controller.step(q, self._xdot)
        self.watchdog.fresh(stamp)  # no command yet: logs it once
        return self.watchdog.stop(self.controller, q)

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


def stalling(task: Callable[[np.ndarray], np.ndarray], after: int):
    """``task`` for its first ``after`` calls, then no new command (None): a command source
    that stops publishing."""
    calls = 0

    def xdot_des(q: np.ndarray) -> np.ndarray | None:
        nonlocal calls
        calls += 1
        return task(q) if calls <= after else None

    return xdot_des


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
    command_timeout: float = 0.1,
    stall_after: int | None = None,
) -> tuple[ControlLoop, SimulatedRobot]:
    """The loop and a simulated robot at :func:`reaching_start` (with ``stall_after``, the
    task stops giving commands after that many periods)."""
    scene = load_scene(scene_name)
    models = [load_model(model, scene)] if model else shipped_models(scene)
    q0 = reaching_start(scene, models)
    jmap = JointMap(scene)
    robot = SimulatedRobot(scene, q0, dt, jmap.robot_names, noise=noise, seed=seed)
    task = swap_task(scene, q0)
    if stall_after is not None:
        task = stalling(task, stall_after)
    loop = ControlLoop(scene, models, task, jmap, dt=dt, mode=mode, command_timeout=command_timeout)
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
    p.add_argument(
        "--command-timeout", type=float, default=0.1,
        help="oldest task command followed [s]; then the arms ramp to rest",
    )  # fmt: skip
    p.add_argument(
        "--stall-after", type=int, metavar="STEPS",
        help="the task stops giving commands after STEPS periods (shows the stop)",
    )  # fmt: skip
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    loop, robot = build(
        args.scene, args.model, args.dt, args.mode, args.noise,
        command_timeout=args.command_timeout, stall_after=args.stall_after,
    )  # fmt: skip
    report = loop.run(robot, args.steps, realtime=not args.fast)
    print(report.summary())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
