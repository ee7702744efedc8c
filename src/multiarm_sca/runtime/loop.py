"""What a control loop around the controller does besides the step: joint names, stale
commands and statuses.

- :class:`JointMap`: a robot's joint names ↔ the scene order (messages in any order, with
  joints the scene does not control; clear errors for missing, duplicate and unknown names).
- :class:`CommandWatchdog`: told of each new command with its time stamp; a command older than
  ``max_age`` is replaced by a stop: a zero joint command through
  :meth:`SelfCollisionController.filter`, whose acceleration limits bound the change of the
  command per period, so the arms ramp to rest instead of jumping to zero velocity.
- :class:`StatusHandler`: a :class:`StepResult` in, the velocity to send out, with the log and
  the counts: ``solved`` is sent; ``colliding`` (solved while the arms are in contact: the
  velocity pushes them apart) and ``fallback`` are sent with a warning; ``zero`` (and a status
  it does not know, a velocity that is not finite, a step that raised) sends zero velocity
  with a warning. Warnings are rate-limited: at most one per status per ``warn_interval`` seconds,
  with how many occurred since the last one.

```python
jmap = JointMap(scene)                       # left/panda_joint1 <-> left_panda_joint1 ...
watchdog = CommandWatchdog(max_age=0.1)
statuses = StatusHandler(scene.n_active)
# on each command message:       watchdog.command(msg_stamp)
# every period:
q = jmap.to_scene(joint_state)
if watchdog.fresh(now):
    res = ctrl.step(q, xdot_des)             # or ctrl.filter(q, qdot_des)
else:
    res = watchdog.stop(ctrl, q)             # ramps to rest within the acceleration limits
send(jmap.to_robot(statuses.handle(res)))
```

Imports numpy and the scene only.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from multiarm_sca.runtime.controller import SelfCollisionController, StepResult
    from multiarm_sca.scene import Scene

log = logging.getLogger("multiarm_sca.runtime.loop")


class Log(Protocol):
    """What the helpers log through: a ``logging.Logger`` or anything with its ``info`` and
    ``warning`` methods (``%``-style arguments), e.g. a wrapper of a ROS node's logger."""

    def info(self, msg: str, *args: Any) -> Any: ...

    def warning(self, msg: str, *args: Any) -> Any: ...


#: statuses whose velocity is sent to the robot; everything else sends zero velocity
SEND_STATUSES = ("solved", "colliding", "fallback")


class JointMapError(KeyError, ValueError):
    """Joint names that do not fit the scene: missing, duplicate or unknown (a ``KeyError`` and
    a ``ValueError``, so either catches it)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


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


def _duplicates(names: Sequence[str]) -> list[str]:
    return sorted(n for n, k in Counter(names).items() if k > 1)


class JointMap:
    """Maps between a robot's joint names and the scene order.

    Args:
        scene: the scene (its ``joint_names`` are ``arm/joint``).
        robot_name: the robot's name of each scene joint (default :func:`ros_style_name`).
        names: the robot's names given explicitly, one per scene joint, scene order.
        mapping: robot names of some scene joints, ``{scene name: robot name}``; the others
            keep ``robot_name``'s.

    Messages may list the joints in any order and contain joints the scene does not control;
    the index of a message layout is computed once and reused while the layout stays the same.

    Raises:
        JointMapError: ``names`` of another length than the scene's joints, robot names that
            are not distinct, ``mapping`` keys that are not scene joints, both ``names`` and
            ``mapping``.
    """

    def __init__(
        self,
        scene: Scene,
        robot_name: Callable[[str], str] = ros_style_name,
        names: Sequence[str] | None = None,
        mapping: Mapping[str, str] | None = None,
    ):
        self.scene_names = list(scene.joint_names)
        n = len(self.scene_names)
        if names is not None and mapping is not None:
            raise JointMapError("give the robot joint names either as names or as mapping")
        if names is not None:
            if isinstance(names, str):
                raise JointMapError("names must be a sequence of joint names, not one string")
            robot = [str(r) for r in names]
            if len(robot) != n:
                raise JointMapError(
                    f"{len(robot)} robot joint names for the scene's {n} joints "
                    f"({', '.join(self.scene_names)})"
                )
        else:
            given = dict(mapping or {})
            unknown = sorted(set(given) - set(self.scene_names))
            if unknown:
                raise JointMapError(
                    f"mapping names joint(s) the scene does not have: {', '.join(unknown)} "
                    f"(scene joints: {', '.join(self.scene_names)})"
                )
            robot = [str(given.get(s, robot_name(s))) for s in self.scene_names]
        dup = _duplicates(robot)
        if dup:
            raise JointMapError(
                f"the robot joint names must be distinct, one per scene joint: "
                f"{', '.join(dup)} given for several scene joints"
            )
        self.robot_names = robot
        self._where = {r: i for i, r in enumerate(robot)}
        self._layout: tuple[str, ...] | None = None
        self._index = np.zeros(n, dtype=np.intp)

    @property
    def n(self) -> int:
        """Number of scene joints."""
        return len(self.scene_names)

    def index(self, names: Sequence[str]) -> np.ndarray:
        """Positions in a message with joint ``names`` of the scene joints, scene order.

        Raises:
            JointMapError: the message lacks scene joints or names a joint twice.
        """
        layout = tuple(names)
        if layout != self._layout:
            dup = _duplicates(layout)
            if dup:
                raise JointMapError(f"joint state names joint(s) twice: {', '.join(dup)}")
            where = {n: i for i, n in enumerate(layout)}
            missing = [r for r in self.robot_names if r not in where]
            if missing:
                raise JointMapError(f"joint state lacks the scene joint(s) {', '.join(missing)}")
            self._index = np.array([where[r] for r in self.robot_names], dtype=np.intp)
            self._layout = layout
        return self._index

    def values_to_scene(
        self, names: Sequence[str], values: Any, what: str = "values"
    ) -> np.ndarray:
        """``values`` listed by joint ``names`` (a message's order) in scene order (n,).

        Raises:
            JointMapError: missing or duplicate names, or not one value per name.
        """
        v = np.asarray(values, dtype=float).reshape(-1)
        if v.size != len(names):
            raise JointMapError(f"{v.size} {what} for {len(names)} joint names")
        return v[self.index(names)]

    def to_scene(self, msg: Any) -> np.ndarray:
        """q in scene order (n_active,) from a message with ``name`` and ``position``."""
        return self.values_to_scene(msg.name, msg.position, "positions")

    def from_robot_order(self, values: Any) -> np.ndarray:
        """Values listed in ``robot_names`` order (a message without names) in scene order.

        Raises:
            JointMapError: not one value per scene joint.
        """
        v = np.asarray(values, dtype=float).reshape(-1)
        if v.size != self.n:
            raise JointMapError(f"{v.size} values for the scene's {self.n} joints")
        return v

    def robot_index(self, name: str) -> int:
        """Scene index of the robot joint ``name``.

        Raises:
            JointMapError: not a robot joint name of this map.
        """
        try:
            return self._where[name]
        except KeyError:
            raise JointMapError(
                f"unknown joint {name!r} (robot joints: {', '.join(self.robot_names)})"
            ) from None

    def to_robot(self, values: Any, mode: str = "velocity") -> JointCommand:
        """A command in the robot's names from values in scene order.

        Raises:
            JointMapError: not one value per scene joint.
        """
        v = np.array(values, dtype=float).reshape(-1)
        if v.size != self.n:
            raise JointMapError(f"{v.size} values for the scene's {self.n} joints")
        return JointCommand(list(self.robot_names), v, mode)


class CommandWatchdog:
    """Stops the arms when the command goes stale.

    Tell it of each new command with :meth:`command` (its time stamp [s]); every period ask
    :meth:`fresh` with the current time on the same clock. A command older than ``max_age``
    (or none yet) is not fresh: run :meth:`stop` instead of the command, which filters a zero
    joint command through the controller (:meth:`SelfCollisionController.filter`): the
    acceleration limits bound the change from the previous command, so the velocity ramps to
    zero instead of jumping there. A fresh command resumes at once. The watchdog logs the
    change to stopping (a warning with the command's age), the arms at rest and the resumption.

    Args:
        max_age: oldest command [s] still followed (> 0).
        logger: where the changes are logged.
        rest_tolerance: largest |q̇| [rad/s] that counts as at rest.

    Attributes:
        stopping: True while the command is stale.
        at_rest: True once a stop reached zero velocity (within ``rest_tolerance``).
        stops: how many times a command went stale.
    """

    def __init__(self, max_age: float, logger: Log | None = None, rest_tolerance: float = 1e-9):
        max_age = float(max_age)
        if not (math.isfinite(max_age) and max_age > 0.0):
            raise ValueError(f"max_age must be a finite time > 0 [s], got {max_age}")
        if not (math.isfinite(rest_tolerance) and rest_tolerance >= 0.0):
            raise ValueError(f"rest_tolerance must be finite and ≥ 0, got {rest_tolerance}")
        self.max_age = max_age
        self.log: Log = logger or log
        self.rest_tolerance = float(rest_tolerance)
        self.stamp = -math.inf
        self.stopping = False
        self.at_rest = False
        self.stops = 0
        self._zero: np.ndarray | None = None

    def command(self, stamp: float) -> None:
        """A new command with time stamp ``stamp`` [s] arrived (an older stamp than the last
        one's is ignored: messages out of order do not make the command younger).

        Raises:
            ValueError: ``stamp`` is not finite.
        """
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise ValueError(f"command time stamp must be finite, got {stamp}")
        self.stamp = max(self.stamp, stamp)

    def age(self, now: float) -> float:
        """Age [s] of the last command at ``now`` (inf before the first)."""
        return float(now) - self.stamp

    def fresh(self, now: float) -> bool:
        """True if the last command is at most ``max_age`` old at ``now`` (logs the changes)."""
        age = self.age(now)
        fresh = age <= self.max_age
        if fresh and self.stopping:
            self.log.info("command resumed (%.3f s old)", age)
            self.stopping = False
            self.at_rest = False
        elif not fresh and not self.stopping:
            self.stopping = True
            self.at_rest = False
            self.stops += 1
            if math.isfinite(age):
                self.log.warning(
                    "command is %.3f s old (max %.3f s): stopping within the acceleration limits",
                    age,
                    self.max_age,
                )
            else:
                self.log.info("no command yet: holding still")
        return fresh

    def stop(
        self,
        ctrl: SelfCollisionController,
        q: np.ndarray,
        qdot_measured: np.ndarray | None = None,
    ) -> StepResult:
        """One period of the stop: a zero joint command through ``ctrl.filter`` (its result:
        the velocity ramps to zero within the limits, and keeps the arms clear)."""
        n = ctrl.scene.n_active
        if self._zero is None or self._zero.shape != (n,):
            self._zero = np.zeros(n)
        res = ctrl.filter(q, self._zero, qdot_measured)
        if (
            not self.at_rest
            and str(res.status) in SEND_STATUSES
            and float(np.max(np.abs(res.qdot), initial=0.0)) <= self.rest_tolerance
        ):
            self.at_rest = True
            if self.stopping and math.isfinite(self.stamp):
                self.log.info("stopped: the arms are at rest")
        return res


class StatusHandler:
    """Turns each step's result into the velocity to send, logs and counts.

    ``solved``: its velocity is sent. ``colliding`` (solved in contact, the velocity pushes
    the arms apart) and ``fallback`` (inside the velocity box, from a checked solver status):
    sent with a warning. ``zero``, a status this handler does not know and a
    velocity that is not finite: zero velocity with a warning. :meth:`failed` (a step that
    raised, e.g. for a measured q that is not finite): zero velocity with a warning; after
    ``max_errors`` failures in a row it raises.

    Warnings are rate-limited per status: the first is logged, then at most one per
    ``warn_interval`` seconds (of ``clock``), each with how many occurred since the last one
    and in all.

    Args:
        n_active: number of joints of the commands.
        logger: where the warnings go.
        warn_interval: shortest time [s] between two warnings of one status (0: every one).
        max_errors: consecutive failed steps that stop the loop (:meth:`failed` raises).
        clock: the time [s] of the rate limit (default ``time.monotonic``); ``now`` arguments
            override it.

    Attributes:
        counts: ``Counter`` of the statuses handled (``"error"`` for the failed steps).
        sent: how many velocities of a step were sent (``solved``, ``colliding``,
            ``fallback``).
        consecutive_errors: failed steps since the last step that did not raise.
    """

    def __init__(
        self,
        n_active: int,
        logger: Log | None = None,
        warn_interval: float = 1.0,
        max_errors: int = 10,
        clock: Callable[[], float] = time.monotonic,
    ):
        if int(n_active) != n_active or n_active < 1:
            raise ValueError(f"n_active must be a positive integer, got {n_active}")
        if not (math.isfinite(warn_interval) and warn_interval >= 0.0):
            raise ValueError(f"warn_interval must be finite and ≥ 0 [s], got {warn_interval}")
        if int(max_errors) != max_errors or max_errors < 1:
            raise ValueError(f"max_errors must be a positive integer, got {max_errors}")
        self.n = int(n_active)
        self.log: Log = logger or log
        self.warn_interval = float(warn_interval)
        self.max_errors = int(max_errors)
        self.clock = clock
        self.counts: Counter[str] = Counter()
        self.sent = 0
        self.consecutive_errors = 0
        self._zero = np.zeros(self.n)
        self._last_warn: dict[str, float] = {}
        self._since_warn: Counter[str] = Counter()

    def handle(self, res: StepResult, now: float | None = None) -> np.ndarray:
        """The velocity (n_active,) [rad/s] to send for step result ``res``."""
        self.consecutive_errors = 0
        status = str(res.status)
        self.counts[status] += 1
        qdot = np.asarray(res.qdot, dtype=float)
        good = qdot.shape == (self.n,) and bool(np.all(np.isfinite(qdot)))
        if status in SEND_STATUSES and good:
            self.sent += 1
            if status == "fallback":
                self._warn(status, now, "status fallback (%s), sending its velocity", res.solver)
            elif status == "colliding":
                self._warn(
                    status, now, "status colliding (clearance %.4f m): sending the velocity "
                    "that pushes the arms apart", res.clearance,
                )  # fmt: skip
            return qdot
        if status in SEND_STATUSES:
            self._warn(status, now, "status %s with an unusable velocity, sending zero", status)
        else:
            self._warn(status, now, "status %s (%s), sending zero velocity", status, res.solver)
        return self._zero

    def failed(self, exc: BaseException, now: float | None = None) -> np.ndarray:
        """Zero velocity for a step that raised ``exc``.

        Raises:
            RuntimeError: the ``max_errors``-th failure in a row (from ``exc``).
        """
        self.counts["error"] += 1
        self.consecutive_errors += 1
        if self.consecutive_errors >= self.max_errors:
            raise RuntimeError(f"{self.max_errors} consecutive failed steps: {exc}") from exc
        self._warn("error", now, "step failed, sending zero velocity: %s", exc)
        return self._zero

    def summary(self) -> str:
        """The counts in one line, e.g. ``solved 980, fallback 20``."""
        return ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items())) or "no step"

    def _warn(self, status: str, now: float | None, msg: str, *args: object) -> None:
        t = self.clock() if now is None else float(now)
        self._since_warn[status] += 1
        last = self._last_warn.get(status)
        if last is not None and t - last < self.warn_interval:
            return
        n_since = self._since_warn.pop(status)
        self._last_warn[status] = t
        self.log.warning(
            msg + " [%d since the last such warning, %d in all]",
            *args,
            n_since,
            self.counts[status],
        )


__all__ = [
    "SEND_STATUSES",
    "CommandWatchdog",
    "JointCommand",
    "JointMap",
    "JointMapError",
    "JointState",
    "StatusHandler",
    "ros_style_name",
]
