"""The settings of the self-collision controller, in one validated value."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np

from multiarm_sca.runtime.barrier import BarrierSettings
from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.gamma import PRECISIONS
from multiarm_sca.scene.joints import MEASURED_Q_TOLERANCE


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
        for name in ("max_task_speed", "max_task_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ControllerError(f"{name} must be a finite number > 0, got {value}", value)
        if not (math.isfinite(self.q_tolerance) and self.q_tolerance >= 0):
            raise ControllerError(
                f"q_tolerance must be a finite number >= 0 [rad], got {self.q_tolerance}"
            )
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ControllerError(f"dt must be > 0 [s], got {self.dt}", self.dt)
        if self.k * self.dt >= 1:
            raise ControllerError(
                f"k·dt = {self.k * self.dt:g} must be < 1 for the discrete barrier "
                f"(k={self.k}, dt={self.dt})",
                self.k,
            )
        if not (0 < self.velocity_scale <= 1):
            raise ControllerError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")
        if not self.rho > 0:
            raise ControllerError(f"rho must be > 0, got {self.rho}", self.rho)
        if self.precision not in PRECISIONS:
            raise ControllerError(
                f"precision must be one of {PRECISIONS}, got {self.precision!r}", self.precision
            )
        if not (self.limit_margin > 0 and 0 < self.limit_gain <= 1):
            raise ControllerError(
                f"limit_margin must be > 0 and limit_gain in (0, 1], got {self.limit_margin} "
                f"and {self.limit_gain}"
            )
        for what, m in [("margin", self.margin), *(self.pair_margins or {}).items()]:
            if not (isinstance(m, (int, float)) and math.isfinite(m) and m >= 0):
                raise ControllerError(f"clearance margin of {what} must be ≥ 0 [m], got {m}", m)
        if self.approach_speed is not None and not (
            math.isfinite(self.approach_speed) and self.approach_speed > 0
        ):
            raise ControllerError(f"approach_speed must be > 0 [m/s], got {self.approach_speed}")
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
