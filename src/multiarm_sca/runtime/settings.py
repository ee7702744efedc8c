"""The settings of the self-collision controller, in one validated value."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from multiarm_sca.runtime.barrier import BarrierSettings
from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.gamma import PRECISIONS
from multiarm_sca.scene.joints import MEASURED_Q_TOLERANCE, as_real_array


@dataclass(frozen=True)
class ControllerSettings:
    """What a :class:`~multiarm_sca.runtime.SelfCollisionController` is built with.

    Attributes:
        dt: control period [s] (position-limit shaping and the ``k·dt < 1`` check).
        k: barrier gain [1/s] of ``−∇Γᵀq̇ ≤ k·log(Γ − 1)``.
        delta: tangent continuation of the log below ``Γ − 1 = delta``.
        push_fraction: η, cap of the demanded rate as a fraction of the box's best rate.
        weights: joint-velocity weight W (scalar, (n,) or (n, n) symmetric positive definite).
        rho: task-slack weight ρ > 0.
        twist: track full twists (``xdot_des`` (n_arms, 6): linear then angular velocity,
            world frame, at the task-frame origin) instead of linear velocities (n_arms, 3).
        velocity_scale: fraction (0, 1] of the URDF velocity limits used as the velocity box.
        limit_margin: distance [rad] to a position limit where the box starts shrinking.
        limit_gain: fraction (0, 1] of the remaining distance to a limit one step may cover.
        eps_abs: proxsuite absolute tolerance.
        tol: accepted primal residual of a solution.
        keep_duals: keep the QP multipliers in ``last_solve`` (for KKT checks).
        precision: of the models' Γ and ∇Γ in the step, ``"float32"`` (the control loop's
            default, see :mod:`multiarm_sca.runtime.gamma`) or ``"float64"``.
        max_task_speed: largest linear speed [m/s] of a task frame passed to the QP; a
            command with a faster arm is scaled down as a whole (direction kept, the scale in
            ``StepResult.command_scale``). Far faster than an arm moves (a Panda's hand: 1.7
            m/s), it only stops commands that would wreck the QP's numerics (1e6, 1e300).
        max_task_rate: the same for the angular part of twists [rad/s].
        q_tolerance: distance [rad or m] past a position limit within which a measured q is
            clamped onto the limit (``StepResult.q_clamped``); further out the step returns
            ``zero`` (q̇ = 0). Default :data:`~multiarm_sca.scene.joints.MEASURED_Q_TOLERANCE`.
        margin: clearance margin m [m] of ``−∇dᵀq̇ ≤ k·(d − m)`` (clearance sources and the
            near field), for every arm pair not in ``pair_margins``.
        pair_margins: margins [m] of single arm pairs, ``{"left,right": 0.02}`` (names or
            indices, as :meth:`Scene.arm_pair` reads them).
        limits: bound every command by the joints' acceleration and jerk limits
            (``Scene.acceleration_limit``, ``jerk_limit``) from the previous command, leave
            room to brake before the position limits and the barriers
            (:class:`~multiarm_sca.runtime.limits.MotionLimits`); False: velocity and position
            limits only, as before the limits existed.
        brake: β ∈ (0, 1], the share of the guaranteed deceleration the barriers' braking
            bound counts on (:class:`~multiarm_sca.runtime.barrier.BarrierSettings`).
        approach_speed: with the limits and a near field, the fastest approach [m/s] of two
            bodies the near field's activation must brake before the margin
            (:func:`~multiarm_sca.runtime.controller.brake_speed`); a smaller activation is a
            :class:`ControllerError` naming the one needed. None: not checked
            (``SelfCollisionController.brake_speed`` still says what the activation brakes).


    Every field is checked on construction by its entry of ``_CHECKS`` (numbers: real,
    finite, in range, numpy scalars accepted and stored as float; flags: ``bool`` only).

    Raises:
        ControllerError: naming the setting, its range and the value.
    """

    dt: float = 0.002
    k: float = 10.0
    delta: float = 0.05
    push_fraction: float = 0.5
    weights: np.ndarray | float = 1e-3
    rho: float = 1.0
    twist: bool = False
    velocity_scale: float = 1.0
    limit_margin: float = 0.1
    limit_gain: float = 0.5
    eps_abs: float = 1e-9
    tol: float = 1e-6
    keep_duals: bool = False
    precision: str = "float32"
    max_task_speed: float = 2.0
    max_task_rate: float = 6.0
    q_tolerance: float = MEASURED_Q_TOLERANCE
    margin: float = 0.01
    pair_margins: Mapping[str, float] | None = None
    limits: bool = True
    brake: float = 0.5
    approach_speed: float | None = None

    def __post_init__(self) -> None:
        for name, check in _CHECKS.items():  # each field alone, normalised (float, bool)
            object.__setattr__(self, name, check(name, getattr(self, name)))
        if self.k * self.dt >= 1:
            raise ControllerError(
                f"k·dt = {self.k * self.dt:g} must be < 1 for the discrete barrier "
                f"(k={self.k}, dt={self.dt})",
                self.k,
            )
        try:
            self.barrier  # noqa: B018 (validates k, delta, push_fraction)
        except ValueError as exc:
            raise ControllerError(str(exc)) from None

    @property
    def barrier(self) -> BarrierSettings:
        """The collision-constraint part of the settings."""
        return BarrierSettings(
            k=self.k, delta=self.delta, push_fraction=self.push_fraction, brake=self.brake
        )

    @property
    def task_dim(self) -> int:
        """Rows of the task per arm: 6 with twists, else 3."""
        return 6 if self.twist else 3

    def with_options(self, **options) -> ControllerSettings:
        """A copy with some fields replaced; an unknown name is a :class:`ControllerError`."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise ControllerError(
                f"unknown controller setting(s) {', '.join(unknown)} "
                f"(settings: {', '.join(sorted(names))})"
            )
        return replace(self, **options)


# ---------------------------------------------------------------------- validation
#: a setting's check: (name, value) -> the value normalised, or ControllerError naming it
Check = Callable[[str, Any], Any]


def _real(name: str, value: Any) -> float:
    """A real number (int, float or numpy scalar of either; not bool, not complex) as float64."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ControllerError(
            f"{name} must be a real number, got {value!r} ({type(value).__name__})", value
        )
    return float(value)


def real(
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = True,
    high_open: bool = False,
    unit: str = "",
) -> Check:
    """Check: a finite real number in the interval (``low``, ``high``] (``low_open``,
    ``high_open`` choose the brackets); the message names the setting and the interval."""

    if low == -math.inf and high == math.inf:
        where = ""
    elif high == math.inf:
        where = f" {'>' if low_open else '≥'} {low:g}"
    else:
        where = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    suffix = f" [{unit}]" if unit else ""

    def check(name: str, value: Any) -> float:
        v = _real(name, value)
        inside = (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
        if not (math.isfinite(v) and inside):
            raise ControllerError(
                f"{name} must be a finite number{where}{suffix}, got {value!r}", value
            )
        return v

    return check


def boolean(name: str, value: Any) -> bool:
    """Check: True or False (numpy's too); ``"no"``, 0 or None are refused, not read as truth
    values."""
    if not isinstance(value, bool | np.bool_):
        raise ControllerError(
            f"{name} must be True or False, got {value!r} ({type(value).__name__})", value
        )
    return bool(value)


def one_of(*choices: str) -> Check:
    """Check: one of ``choices``."""

    def check(name: str, value: Any) -> str:
        if not isinstance(value, str) or value not in choices:
            raise ControllerError(f"{name} must be one of {choices}, got {value!r}", value)
        return value

    return check


def _pair_margins(name: str, value: Any) -> Mapping[str, float] | None:
    """Check: None, or a mapping of arm pairs (names or indices, see ``Scene.arm_pair``) to
    margins ≥ 0 [m]."""
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise ControllerError(
            f"{name} must map arm pairs to margins [m], e.g. {{'left,right': 0.02}}, got "
            f"{type(value).__name__}",
            value,
        )
    margin = real(0.0, low_open=False, unit="m")
    return {key: margin(f"{name}[{key!r}]", m) for key, m in value.items()}


def _weights(name: str, value: Any) -> np.ndarray | float:
    """Check: a finite real number or array of them (its shape and definiteness are checked
    against the scene's n by the controller)."""
    if isinstance(value, np.ndarray | list | tuple):
        arr = as_real_array(value, name, ControllerError)
        if not np.all(np.isfinite(arr)):
            raise ControllerError(f"{name} must be finite, got {value!r}", value)
        return arr
    return real()(name, value)


#: the check of each setting (a field without an entry is not checked here)
_CHECKS: dict[str, Check] = {
    "dt": real(0.0, unit="s"),
    "k": real(0.0, unit="1/s"),
    "delta": real(0.0, 1.0, high_open=True),
    "push_fraction": real(0.0, 1.0),
    "weights": _weights,
    "rho": real(0.0),
    "twist": boolean,
    "velocity_scale": real(0.0, 1.0),
    "limit_margin": real(0.0, unit="rad"),
    "limit_gain": real(0.0, 1.0),
    "eps_abs": real(0.0),
    "tol": real(0.0),
    "keep_duals": boolean,
    "precision": one_of(*PRECISIONS),
    "max_task_speed": real(0.0, unit="m/s"),
    "max_task_rate": real(0.0, unit="rad/s"),
    "q_tolerance": real(0.0, low_open=False, unit="rad"),
    "margin": real(0.0, low_open=False, unit="m"),
    "pair_margins": _pair_margins,
    "limits": boolean,
    "brake": real(0.0, 1.0),
    "approach_speed": lambda name, v: None if v is None else real(0.0, unit="m/s")(name, v),
}


def check_near_field_options(
    activation: Any, arm_pairs: Any, max_rows: Any, n_geometry_pairs: int
) -> tuple[float, int]:
    """The options of a :class:`~multiarm_sca.runtime.nearfield.NearField`, checked:
    ``activation`` a distance > 0 [m]; ``arm_pairs`` None or a non-empty sequence;
    ``max_rows`` an integer ≥ 1, capped to ``n_geometry_pairs`` (more rows than pairs could
    never be filled, and their buffers are allocated: ``10**6`` would take terabytes).
    Returns (activation, max_rows).

    Raises:
        ControllerError: naming the option and the value.
    """
    activation = real(0.0, unit="m")("activation", activation)
    if arm_pairs is not None and (isinstance(arm_pairs, str) or len(arm_pairs) == 0):
        raise ControllerError(
            f"arm_pairs must be None (every arm pair) or a non-empty sequence of arm pairs, "
            f"got {arm_pairs!r}",
            arm_pairs,
        )
    if isinstance(max_rows, bool | np.bool_) or not isinstance(max_rows, numbers.Integral):
        raise ControllerError(f"max_rows must be an integer, got {max_rows!r}", max_rows)
    if int(max_rows) < 1:
        raise ControllerError(f"max_rows must be ≥ 1, got {max_rows}", max_rows)
    return activation, min(int(max_rows), max(n_geometry_pairs, 1))
