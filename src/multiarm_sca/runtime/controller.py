"""The self-collision avoidance controller: desired task velocities in, safe joint velocities out.

Each :meth:`SelfCollisionController.step` computes, in one forward-kinematics pass, φ(q), ∂φ/∂q
and the task Jacobians; evaluates every model's Γᵢ and ∇Γᵢ from them; refills the control QP of
:func:`~multiarm_sca.runtime.qp.build_qp` in place (the same matrices) and solves it with
proxsuite (warm started). The
collision constraint of each model, ``−∇Γᵢᵀq̇ ≤ max(r(Γᵢ), −η·Γ̇ᵢ_max)`` with
``r(Γ) = k·log(Γ − 1)`` (tangent-continued below ``Γ − 1 = δ``), keeps, in continuous time,

    **Γᵢ(t) ≥ min(Γᵢ(0), 2)** for every model i, and Γᵢ non-decreasing while Γᵢ < 2,

and pushes out of Γᵢ ≤ 1 at a positive rate (where ∇Γᵢ ≠ 0 and the velocity box allows
motion along it); in discrete time (``k·dt < 1``) this holds to first order in dt, the
curvature of Γ adding a deficit O(dt) (see :mod:`.barrier`). The invariant holds while the
control QP is solved (status ``solved``).

Clearance rows (optional, beside the Γ rows): for each clearance source (``clearance=``, any
object with ``clearance_and_grad(q)``, e.g. a learned clearance model) and each geometry pair
of the exact near field (``near_field=``, :mod:`.nearfield`) below its activation distance,
``−∇dᵀq̇ ≤ max(k·(d − m), −η·ḋ_max)`` with the margin m [m] of its arm pair
(``ControllerSettings.margin`` / ``pair_margins``). In continuous time it keeps
**d(t) ≥ min(d(0), m)** and pushes d back up to m from below (see
:meth:`.barrier.BarrierSettings.clearance_bounds`).

Statuses: ``solved`` (the control QP, verified); ``colliding`` (the same, while the arms
are in contact: a clearance or near-field distance below 0; the velocity pushes them apart);
``fallback`` (the control QP failed or was
infeasible, e.g. two models demanding opposite motions: the velocity of the fallback QP, which
violates the collision constraints least and ignores the task); ``zero`` (the fallback failed
too, a model returned a non-finite Γ, or the measured q lies further than the tolerance past a
position limit: q̇ = 0, which is always inside the velocity box).

Inputs that could knock the loop out of real time are handled before the QP: a measured q up
to ``q_tolerance`` past a limit is clamped onto it (``StepResult.q_clamped``), a command faster
than ``max_task_speed`` is scaled down (``StepResult.command_scale``); a solve that is refused
is never warm started from (the solver starts on a new proxsuite object).
"""

from __future__ import annotations

import functools
import math
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import ParamSpec, TypeVar

import numpy as np

from multiarm_sca.runtime import native as native_module
from multiarm_sca.runtime.clearance import ClearanceModel
from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.gamma import GammaModel
from multiarm_sca.runtime.joint_filter import FilterQP, command_bound, unchanged
from multiarm_sca.runtime.limits import RELAXED, MotionLimits, VelocityBounds
from multiarm_sca.runtime.native import ENV as NATIVE_ENV
from multiarm_sca.runtime.native import wanted as native_wanted
from multiarm_sca.runtime.native_step import NativeQPSolver, NativeStep, Unsupported
from multiarm_sca.runtime.nearfield import NearField, NearFieldState
from multiarm_sca.runtime.qp import (
    ControlQP,
    build_fallback_qp,
    build_qp,
    fill_clearance_rows,
    fill_collision_rows,
)
from multiarm_sca.runtime.settings import ControllerSettings
from multiarm_sca.runtime.solver import DenseQPSolver, SolveResult, is_diagonal
from multiarm_sca.scene import JointVectorError, Scene, SceneError
from multiarm_sca.scene.joints import as_real_array

#: the near field's activation distance must exceed every margin by this much [m]: a pair
#: without a row is at least that far from its margin, more than one step can cover
ACTIVATION_BUFFER = 0.005

P = ParamSpec("P")
R = TypeVar("R")


def brake_speed(band: float, motion: MotionLimits, brake: float) -> float:
    """The fastest approach V [m/s] of two bodies that rows appearing ``band`` [m] above the
    margin brake before it, under the acceleration limits of ``motion``.

    A pair's row appears at d ≤ activation (one step later at most: d ≥ activation − V·dt).
    With ḋ = ∇dᵀq̇ = −V, braking every joint at β·aⱼ (β = ``brake``) after a reaction time
    τⱼ = dt + aⱼ/Jⱼ covers ``V·τ + Σⱼ |∇dⱼ|·q̇ⱼ²/(2β·aⱼ)``; by Cauchy–Schwarz
    ``Σⱼ |∇dⱼ| q̇ⱼ²/aⱼ ≤ V_abs·maxⱼ |q̇ⱼ|/aⱼ`` with V_abs = Σⱼ |∇dⱼ q̇ⱼ| (= V when every joint
    approaches), so with the joints within their velocity limits vⱼ the distance is at most
    ``V·(dt + τ_max + T/(2β))``, T = maxⱼ vⱼ/aⱼ (the longest stop of a joint from its
    velocity limit). The band must hold it: ``V ≤ band / (dt + τ_max + T/(2β))``. A bound
    free of the geometry, and pessimistic: it assumes the slowest-braking joint carries the
    whole approach at its velocity limit.
    """
    if band <= 0:
        return 0.0
    v = motion.bounds.velocity_limit
    t_stop = float(np.max(v / motion.acceleration))
    return band / (motion.dt + float(np.max(motion.tau)) + t_stop / (2.0 * brake))


class StepStatus(StrEnum):
    """How the returned velocity was obtained (compare with strings: ``status == "solved"``)."""

    SOLVED = "solved"
    #: solved while the arms are in contact (a clearance or near-field distance below 0; a
    #: Γ below 1 alone does not count: Γ is a classifier's score): the velocity pushes them
    #: apart, within the limits unless ``limits_relaxed`` says otherwise; send it
    COLLIDING = "colliding"
    FALLBACK = "fallback"
    ZERO = "zero"

    def __str__(self) -> str:
        return self.value


@dataclass(slots=True)
class StepTimings:
    """Wall-clock durations of one step [s]."""

    kinematics: float = 0.0  # φ, ∂φ/∂q and task Jacobians (one FK pass)
    gamma: float = 0.0  # Γ, ∇Γ of every model (chain rule included), clearances, near field
    qp_update: float = 0.0  # velocity box, collision bounds, QP matrices
    solve: float = 0.0  # proxsuite (and the fallback, if used)
    total: float = 0.0


@dataclass(slots=True)
class StepResult:
    """Result of :meth:`SelfCollisionController.step`.

    Attributes:
        qdot: (n_active,) joint velocities [rad/s], scene order; always inside the velocity box.
        status: :class:`StepStatus` (``solved`` / ``colliding`` / ``fallback`` / ``zero``).
        gamma: (n_models,) Γᵢ(q) of the models at the input q (in the controller's precision).
        timings: :class:`StepTimings`.
        task_error: (n_arms, 3 or 6) slack ``J q̇ − ẋ_des`` (zeros unless ``solved``).
        solver: proxsuite status of the control QP (and of the fallback, if used), or why
            no QP was solved.
        iterations: proxsuite iterations of the control QP.
        command_scale: factor in (0, 1] the command was scaled by to respect
            ``max_task_speed`` / ``max_task_rate`` (1.0: passed as given).
        q_clamped: how far [rad or m] the input q was past a position limit (0.0: inside);
            within ``q_tolerance`` the step used q clamped onto the limits, beyond it the
            status is ``zero`` (and ``gamma`` is NaN: not evaluated).
        clearance: smallest clearance d [m] of the clearance sources and the near field at
            the input q (inf if none is near or none is used).
        near_pairs: geometry pairs the near field computed exactly at the input q.
        limits_relaxed: which joint limits the command may break (limits on): ``""`` none
            (velocity, position, acceleration and jerk limits all hold), ``"jerk"`` (the
            jerk limit was dropped for some joints: the tighter box was empty or the QP
            infeasible with it), ``"acceleration"`` (the acceleration limit too: safety
            first). Velocity and position limits are never relaxed.
    """

    qdot: np.ndarray
    status: StepStatus
    gamma: np.ndarray
    timings: StepTimings = field(default_factory=StepTimings)
    task_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solver: str = ""
    iterations: int = 0
    command_scale: float = 1.0
    q_clamped: float = 0.0
    clearance: float = math.inf
    near_pairs: int = 0
    limits_relaxed: str = ""

    @property
    def ok(self) -> bool:
        """True if the control QP was solved (``solved``, or ``colliding``: solved in contact;
        the task was tracked as well as allowed)."""
        return self.status == StepStatus.SOLVED or self.status == StepStatus.COLLIDING


def _serialised(method: Callable[P, R]) -> Callable[P, R]:
    """Run a public method of the controller under its lock: calls from several threads are
    served one after the other (they share the QP, the solver and the compiled step's
    buffers). Uncontended, the lock costs well under a microsecond per call."""

    @functools.wraps(method)
    def locked(*args: P.args, **kwargs: P.kwargs) -> R:
        with args[0]._lock:  # type: ignore[attr-defined]
            return method(*args, **kwargs)

    return locked


class LearnedClearanceWarning(UserWarning):
    """A controller's clearance rows come from a learned clearance model alone (no exact near
    field): d̂ is accurate, but its rows have let contacts happen in adversarial motions."""


def _learned_source(src: object) -> bool:
    """Whether a clearance source is a learned clearance model (or a row of one, such as
    :class:`~multiarm_sca.runtime.clearance_rows.NearPairs`' sources)."""
    parent = getattr(src, "parent", None)
    return isinstance(src, ClearanceModel) or isinstance(
        getattr(parent, "model", None), ClearanceModel
    )


class SelfCollisionController:
    """QP controller that tracks task-frame velocities of every arm under self-collision,
    joint-velocity and joint-position constraints.

    Args:
        scene: the scene.
        models: Γ models of this scene (typically one per arm pair).
        dt: control period [s] (shorthand for ``settings.dt``).
        settings: a :class:`~multiarm_sca.runtime.settings.ControllerSettings` (defaults if
            None).
        clearance: clearance sources: objects with ``clearance_and_grad(q) -> (d [m],
            ∇d (n_active,) [m/rad])`` (a learned clearance model, or a
            :class:`~multiarm_sca.runtime.nearfield.NearField`), each one row
            ``−∇dᵀq̇ ≤ k·(d − m)``; d = +inf means nothing near (no row). A source's margin is
            that of its ``arms`` attribute (an arm pair) if it has one.
        near_field: a :class:`~multiarm_sca.runtime.nearfield.NearField` of this scene: one
            such row per geometry pair it computes exactly (up to its ``max_rows``), from the
            controller's own forward-kinematics pass.
        native: run the step in C++ (:mod:`.native_step`): ``None`` (default) when the
            extension is built with the step, ``MULTIARM_SCA_NATIVE`` is not ``0`` and the
            configuration is supported (every model compiled, a ``near_field`` compiled
            too, the scene's joints revolute or prismatic); ``True`` requires it
            (``ControllerError`` with the reason); ``False`` keeps Python. ``compiled`` says
            which runs, ``compiled_reason`` why not. Clearance sources are supported (their
            rows are filled in Python); the near field's rows are filled inside the C++ step.
        **options: fields of the settings to replace (``k=5.0``, ``twist=True``, ...).

    Γ rows, clearance rows and near-field rows can be mixed freely; each keeps its own
    invariant (Γ ≥ min(Γ(0), 2), d ≥ min(d(0), m), see :mod:`.barrier`) while the QP is solved.

    Threads: a controller may be shared; ``step``, ``reset``, ``velocity_box``, ``build_qp``
    and ``build_fallback_qp`` take its lock, so that concurrent calls are served one after
    the other (each is the call a single thread would have made at that point of the call
    sequence).

    Raises:
        ControllerError: invalid settings, or a model of another scene.
    """

    def __init__(
        self,
        scene: Scene,
        models: Sequence[GammaModel],
        dt: float | None = None,
        settings: ControllerSettings | None = None,
        *,
        clearance: Sequence = (),
        near_field: NearField | None = None,
        native: bool | None = None,
        **options,
    ):
        self._lock = threading.Lock()  # see _serialised
        settings = settings or ControllerSettings()
        if dt is not None:
            options["dt"] = dt
        if options:
            settings = settings.with_options(**options)
        for i, m in enumerate(models):
            if not isinstance(m, GammaModel):
                raise ControllerError(f"model {i} is a {type(m).__name__}, not a GammaModel", m)
            if m.scene.fingerprint != scene.fingerprint:
                raise ControllerError(
                    f"model {i} ({m.arms[0]}-{m.arms[1]}) belongs to scene '{m.scene.name}', "
                    f"not to '{scene.name}'",
                    m,
                )
        for i, src in enumerate(clearance):
            if not callable(getattr(src, "clearance_and_grad", None)):
                raise ControllerError(
                    f"clearance source {i} ({type(src).__name__}) has no clearance_and_grad(q)",
                    src,
                )
        if near_field is None and any(_learned_source(src) for src in clearance):
            warnings.warn(
                "a learned clearance model as the only clearance rows does not keep the arms "
                "apart in fast adversarial motions (measured: contacts; see docs/clearance.md, "
                "'Every source side by side'); add near_field=NearField(scene) for safety",
                LearnedClearanceWarning,
                stacklevel=2,
            )
        if near_field is not None and (
            not isinstance(near_field, NearField)
            or near_field.scene.fingerprint != scene.fingerprint
        ):
            raise ControllerError("near_field must be a NearField of this scene", near_field)
        self.settings = s = settings
        self.precision = s.precision
        self.barrier = s.barrier
        try:
            self.bounds = VelocityBounds(
                scene.lower, scene.upper, s.velocity_scale * scene.velocity_limit, s.dt,
                margin=s.limit_margin, gain=s.limit_gain,
            )  # fmt: skip
        except ValueError as exc:
            raise ControllerError(str(exc)) from None
        self.scene = scene
        n = scene.n_active
        #: the acceleration and jerk bounds (None: limits off) and the previous command's
        #: state they start from: q̇ₚ [rad/s] and its acceleration aₚ [rad/s²]
        self.motion: MotionLimits | None = None
        self._accel: np.ndarray | None = None
        if s.limits:
            try:
                self.motion = MotionLimits(
                    self.bounds, scene.acceleration_limit, scene.jerk_limit, s.dt
                )
            except ValueError as exc:
                raise ControllerError(str(exc)) from None
            self._accel = self.motion.acceleration
        #: what the rows' bounds take with the limits: (accel, velocity box B), else ()
        self._limited: tuple = (
            (self._accel, (self.motion._b_lo, self.motion._b_hi)) if self.motion else ()
        )
        self._qdot_prev = np.zeros(n)
        self._acc_prev = np.zeros(n)
        # each controller evaluates its own copies (own buffers): controllers that share a
        # model may run in different threads
        self.models = [m.copy() for m in models]
        self.max_task_speed = float(s.max_task_speed)
        self.max_task_rate = float(s.max_task_rate)
        self.q_tolerance = float(s.q_tolerance)
        self.dt = float(s.dt)
        self.twist = bool(s.twist)
        self.weights = weights = s.weights
        self.rho = rho = float(s.rho)
        n_arms = len(scene.arms)
        self.task_dim = s.task_dim
        self.n_task = n_arms * self.task_dim
        p = len(self.models)
        self._kin = scene.kinematics()
        self._check_q = scene.limits.check
        self._clamp_q = scene.limits.clamp
        # |component| below which no arm's linear or angular speed can exceed its bound
        self._x_small = min(self.max_task_speed, self.max_task_rate) / math.sqrt(3.0)
        self._gammas = np.zeros(p)
        self._grads = np.zeros((p, n))
        # clearance rows after the Γ rows: one per source, then the near field's capacity
        self.sources = list(clearance)
        self.near_field = near_field
        self._pair_margin = self._margins(scene, s)
        if near_field is not None:
            worst = float(self._pair_margin[list(near_field.arm_pair_indices)].max())
            if near_field.activation < worst + ACTIVATION_BUFFER:
                raise ControllerError(
                    f"near-field activation {near_field.activation} m must exceed the margin "
                    f"{worst} m by at least {ACTIVATION_BUFFER} m (pairs get rows only below it)",
                    near_field,
                )
        #: the fastest approach [m/s] of a pair (−ḋ as its row appears) that the near field's
        #: rows are guaranteed to brake before its margin (inf: limits off or no near field)
        self.brake_speed = math.inf
        if near_field is not None and self.motion is not None:
            self.brake_speed = brake_speed(
                near_field.activation - worst - ACTIVATION_BUFFER, self.motion, s.brake
            )
            if s.approach_speed is not None and self.brake_speed < s.approach_speed:
                need = (
                    worst
                    + ACTIVATION_BUFFER
                    + s.approach_speed / brake_speed(1.0, self.motion, s.brake)
                )
                raise ControllerError(
                    f"near-field activation {near_field.activation} m brakes approaches up to "
                    f"{self.brake_speed:.3f} m/s within the acceleration limits, below "
                    f"approach_speed {s.approach_speed} m/s: use an activation ≥ {need:.3f} m",
                    near_field,
                )
        c = len(self.sources)
        r = near_field.max_rows if near_field is not None else 0
        self._src_rows = slice(p, p + c)
        self._near_rows = slice(p + c, p + c + r)
        self._src_d = np.full(c, math.inf)
        self._src_g = np.zeros((c, n))
        self._src_m = np.array([self._source_margin(scene, x) for x in self.sources])
        self._near_state: NearFieldState | None = None
        total = p + c + r
        try:
            self._qp = build_qp(
                np.zeros((self.n_task, n)), np.zeros(self.n_task), np.zeros(total),
                np.zeros((total, n)), np.zeros(n), np.zeros(n), weights=weights, rho=rho,
                barrier=self.barrier,
            )  # fmt: skip
            self._fallback = build_fallback_qp(
                np.zeros(total), np.zeros((total, n)), np.zeros(n), np.zeros(n),
                weights=weights, barrier=self.barrier,
            )  # fmt: skip
        except ValueError as exc:
            raise ControllerError(str(exc)) from None
        self._lo = self._qp.l_box[:n]
        self._hi = self._qp.u_box[:n]
        self._C_qdot = self._qp.C[:, :n]
        # per model: the model with its gradient buffer; the q̇ part of its QP row
        self._evaluators = [(m, self._grads[i]) for i, m in enumerate(self.models)]
        self._C_rows = list(self._C_qdot)
        self._A_qdot = self._qp.A[:, :n]  # the task Jacobians are written here
        self._task_into = self._kin.task_jacobian_into
        self._q_shape = (n,)
        self._xdot_shape = (n_arms, self.task_dim)
        self._b = self._qp.b.reshape(self._xdot_shape)  # a view: ẋ_des is written here as given
        H = self._qp.H[:n, :n]
        if not (np.allclose(H, H.T) and np.all(np.linalg.eigvalsh(H) > 0)):
            raise ControllerError("weights must be symmetric positive definite")
        diagonal = is_diagonal(H)  # W diagonal: so are both Hs
        self._solver: DenseQPSolver | NativeQPSolver = DenseQPSolver(
            self._qp.n, self._qp.n_eq, self._qp.n_in, s.eps_abs, tol=s.tol,
            keep_duals=s.keep_duals,
            diagonal_hessian=diagonal, duality_gap=self.motion is not None,
        )  # fmt: skip
        self._fallback_solver = DenseQPSolver(
            self._fallback.n, 0, self._fallback.n_in, s.eps_abs, tol=s.tol,
            keep_duals=s.keep_duals,
            diagonal_hessian=diagonal,
        )  # fmt: skip
        #: the joint-command filter's QP (:meth:`filter`): the same rows and box
        self._filter = FilterQP(H.copy(), self._qp.n_in, s.eps_abs, s.tol)
        self._command_bound = command_bound(self.bounds.velocity_limit)
        self.last_solve: SolveResult | None = None
        # q of the last solve: a warm start from a configuration more than _q_jump away
        # [rad] (ten periods at the fastest joint's limit) is dropped, not used
        self._q_prev = np.full(n, np.nan)
        self._q_jump = 10.0 * self.dt * float(np.max(self.bounds.velocity_limit, initial=0.0))
        self._native: NativeStep | None = None
        self._row_violation: Callable[[np.ndarray], float] | None = None
        self._native_filter: Callable[[np.ndarray, np.ndarray], int] | None = None
        self.compiled, self.compiled_reason = False, ""
        self._attach_native(native)

    @property
    def backend(self) -> str:
        """Which path runs the step, and why: one line (the compiled step or Python, and the
        compiled Γ kernel's copy or why there is none)."""
        where = "compiled step" if self.compiled else f"Python step ({self.compiled_reason})"
        return f"{where}; {native_module.backend()}"

    def _attach_native(self, native: bool | None) -> None:
        """Run the step in C++ if wanted and supported: the QP, Γ and ∇Γ buffers become views
        of the compiled step's memory (filled with the QP built above), so that the Python
        code around the step (command, clearance rows, checks, fallback) reads the same QP."""
        native_module.say_if_missing()
        try:
            if not native_wanted(native):
                self.compiled_reason = f"switched off (native=False or {NATIVE_ENV}=0)"
                return
            nf = self.near_field
            if nf is not None and not nf.step_ready:
                raise Unsupported(
                    "the extension was built without the control step"
                    if nf.native
                    else "the near field runs in Python (NearField(native=False), or the "
                    "extension was built without coal's C++ library)"
                )
            evaluators = []
            for i, m in enumerate(self.models):
                if m._native is None:
                    raise Unsupported(f"model {i} has no compiled evaluator (native=False)")
                evaluators.append(m._native._ev)
            s, b = self.settings, self.bounds
            step = NativeStep(
                self.scene, evaluators,
                [m._use_f32(self.precision) for m in self.models], b.lower, b.upper,
                b.velocity_limit, b.kappa, self.barrier, self.twist,
                len(self.sources) + (self.near_field.max_rows if self.near_field else 0),
                s.eps_abs, self._solver.max_iter, self._solver.diagonal_hessian,
                motion=self.motion,
            )  # fmt: skip
        except (Unsupported, ImportError) as exc:
            if native:
                raise ControllerError(f"the compiled step is not available: {exc}") from None
            self.compiled_reason = str(exc)
            return
        views = step.qp_arrays
        for name, view in views.items():
            view[...] = getattr(self._qp, name)
        if nf is not None:  # its rows are filled inside the compiled step's evaluation
            try:
                nf.attach_step(step.impl, self._near_rows.start, self._pair_margin, self.barrier)
            except ValueError as exc:
                if native:
                    raise ControllerError(f"the compiled step is not available: {exc}") from None
                self.compiled_reason = str(exc)
                return
        self._qp = qp = replace(self._qp, **views)
        n = self.scene.n_active
        self._native = step
        self._row_violation = getattr(step.impl, "row_violation", None)
        self._native_filter = getattr(step.impl, "filter", None)
        self._gammas, self._grads = step.gammas, step.grads
        if self.motion is not None:  # the state the compiled box starts from, shared
            step.qdot_prev[...] = self._qdot_prev
            step.acc_prev[...] = self._acc_prev
            self._qdot_prev, self._acc_prev = step.qdot_prev, step.acc_prev
        self._evaluators = [(m, self._grads[i]) for i, m in enumerate(self.models)]
        self._lo, self._hi = qp.l_box[:n], qp.u_box[:n]
        self._C_qdot = qp.C[:, :n]
        self._C_rows = list(self._C_qdot)
        self._A_qdot = qp.A[:, :n]
        self._b = qp.b.reshape(self._xdot_shape)
        old = self._solver
        step.impl.set_jump(self._q_jump)
        self._solver = NativeQPSolver(
            step.impl, qp.n, old.tol, old.keep_duals, old.eps_abs, old.max_iter,
            old.diagonal_hessian,
        )  # fmt: skip
        self.compiled, self.compiled_reason = True, ""

    def _margins(self, scene: Scene, s: ControllerSettings) -> np.ndarray:
        """(n_arm_pairs,) margin [m] of each arm pair (``scene.arm_pairs`` order)."""
        margins = np.full(len(scene.arm_pairs), float(s.margin))
        for key, m in (s.pair_margins or {}).items():
            try:
                pair = scene.arm_pair(key)
            except SceneError as exc:
                raise ControllerError(f"pair_margins: {exc}", key) from None
            margins[scene.arm_pairs.index(pair)] = float(m)
        return margins

    def _source_margin(self, scene: Scene, src) -> float:
        arms = getattr(src, "arms", None)
        if arms is None:
            return float(self.settings.margin)
        try:
            pair = scene.arm_pair(list(arms))
        except SceneError as exc:
            raise ControllerError(f"clearance source arms {arms}: {exc}", src) from None
        return float(self._pair_margin[scene.arm_pairs.index(pair)])

    def _fill_clearance(
        self, out: ControlQP, lo: np.ndarray, hi: np.ndarray, near: bool = True
    ) -> None:
        """The clearance rows of the sources and (``near``) the near field (after the Γ
        rows)."""
        if self.sources:
            fill_clearance_rows(
                self._src_d, self._src_g, self._src_m, lo, hi, self.barrier, out,
                self._src_rows, *self._limited,
            )  # fmt: skip
            if not bool(np.all(self._src_d > -math.inf)):  # d = NaN or −inf: undefined
                out.finite = False
        if near and self._near_state is not None and self.near_field is not None:
            self.near_field.fill_rows(
                out, self._near_rows, lo, hi, self._pair_margin, self.barrier, *self._limited
            )  # fmt: skip

    def _evaluate_sources(self, q: np.ndarray) -> None:
        """d and ∇d of every clearance source at q, into the rows' buffers."""
        for j, src in enumerate(self.sources):
            self._src_d[j], self._src_g[j] = src.clearance_and_grad(q)

    def _min_clearance(self) -> float:
        d = float(self._src_d.min()) if len(self._src_d) else math.inf
        if self._near_state is not None:
            d = min(d, self._near_state.min_distance)
        return d

    @_serialised
    def reset(self, qdot: np.ndarray | None = None) -> None:
        """Drop the warm start (call between episodes): the next step solves from scratch.
        The limits' state restarts from ``qdot`` (n_active,) [rad/s] at zero acceleration,
        or from rest (q̇ₚ = 0, aₚ = 0) without it."""
        self._solver.reset()
        self._fallback_solver.reset()
        self.last_solve = None
        self._qdot_prev[...] = 0.0 if qdot is None else self._check_qdot(qdot)
        self._acc_prev[...] = 0.0

    @property
    def previous_command(self) -> tuple[np.ndarray, np.ndarray]:
        """(q̇ₚ [rad/s], aₚ [rad/s²]) the next step's acceleration and jerk bounds start from
        (copies)."""
        return self._qdot_prev.copy(), self._acc_prev.copy()

    def _check_qdot(self, qdot, name: str = "qdot") -> np.ndarray:
        v = as_real_array(qdot, name, ControllerError)
        if v.shape != self._q_shape:
            raise ControllerError(
                f"{name} has shape {v.shape}; expected {self._q_shape} (joint velocities "
                f"[rad/s] of {self.scene.n_active} joints, scene order)",
                qdot,
            )
        if not np.all(np.isfinite(v)):
            raise ControllerError(f"{name} is not finite", qdot)
        return v

    # ------------------------------------------------------------------ inputs
    def _check_xdot(self, xdot_des) -> np.ndarray:
        x = as_real_array(xdot_des, "xdot_des", ControllerError)
        shape = (len(self.scene.arms), self.task_dim)
        if x.shape != shape:
            raise ControllerError(
                f"xdot_des has shape {x.shape}; expected {shape} "
                f"({'twists' if self.twist else 'linear velocities'} of "
                f"{', '.join(a.name for a in self.scene.arms)}, world frame)",
                xdot_des,
            )
        if not np.all(np.isfinite(x)):
            raise ControllerError("xdot_des is not finite", xdot_des)
        return x

    # ------------------------------------------------------------------ QP
    def _evaluate(self, q: np.ndarray, timings: StepTimings) -> np.ndarray:
        """One FK pass, the task Jacobians into the QP's A, then Γ/∇Γ of every model into the
        buffers (in C++ when the step is compiled); returns J_task (m, n) (the view of A)."""
        t0 = time.perf_counter()
        if self._native is not None:  # the compiled kinematics and Γ, as the step uses them
            self._evaluate_native(q)
            timings.kinematics, timings.gamma = self._native.impl.timings[:2]
            return self._A_qdot
        kin = self._kin
        kin.update(q, jacobians=True)
        self._task_into(self._A_qdot, self.twist)
        phi, jac = kin.features(), kin.feature_jacobian()
        t1 = time.perf_counter()
        gammas, precision = self._gammas, self.precision
        for i, (model, grad) in enumerate(self._evaluators):
            gammas[i] = model.gamma_and_grad_from_features(phi, jac, grad, precision)[0]
        self._evaluate_sources(q)
        if self.near_field is not None:  # from this FK pass's joint placements and Jacobians
            self._near_state = self.near_field.evaluate_from_data(kin.data)
        timings.kinematics = t1 - t0
        timings.gamma = time.perf_counter() - t1
        return self._A_qdot

    @_serialised
    def velocity_box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̇_min, q̇_max) at q [rad/s] (new arrays; checks q): the velocity and position
        box that every command respects (with the limits: with room to brake before the
        position limits, :meth:`MotionLimits.position_box`; the acceleration and jerk bounds
        of the next step come on top, from the previous command)."""
        q = self.scene.check_q(q)
        if self.motion is None:
            return self._box(q)
        lo, hi = np.empty_like(q), np.empty_like(q)
        self.motion.position_box(q, lo, hi)
        return lo, hi

    def _box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.empty_like(q), np.empty_like(q)
        if self.motion is not None:  # from the current state (the next step's box)
            self.motion(q, self._qdot_prev, self._acc_prev, lo, hi)
        else:
            self.bounds(q, lo, hi)
        return lo, hi

    @_serialised
    def build_qp(self, q: np.ndarray, xdot_des: np.ndarray) -> ControlQP:
        """The control QP at (q, ẋ_des) (a new object, for inspection; checks its inputs)."""
        q = self.scene.check_q(q)
        x = self._check_xdot(xdot_des)
        jt = self._evaluate(q, StepTimings()).copy()
        lo, hi = self._box(q)
        qp = build_qp(
            jt, x.ravel(), self._all(self._gammas), self._all(self._grads), lo, hi,
            weights=self.weights, rho=self.rho, barrier=self.barrier,
        )  # fmt: skip
        fill_collision_rows(self._gammas, self._grads, lo, hi, self.barrier, qp, *self._limited)
        self._fill_clearance(qp, lo, hi)
        return qp

    def _all(self, a: np.ndarray) -> np.ndarray:
        """Γ values or gradients padded with zeros to every collision row (for allocation)."""
        extra = self._qp.n_in - len(a)
        return np.concatenate([a, np.zeros((extra, *a.shape[1:]))]) if extra else a.copy()

    @_serialised
    def build_fallback_qp(self, q: np.ndarray) -> ControlQP:
        """The fallback QP at q (a new object, for inspection)."""
        q = self.scene.check_q(q)
        self._evaluate(q, StepTimings())
        lo, hi = self._box(q)
        fb = build_fallback_qp(
            self._all(self._gammas), self._all(self._grads), lo, hi, weights=self.weights,
            barrier=self.barrier,
        )  # fmt: skip
        fill_collision_rows(self._gammas, self._grads, lo, hi, self.barrier, fb, *self._limited)
        self._fill_clearance(fb, lo, hi)
        return fb

    def _fallback_velocity(
        self, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[StepStatus, np.ndarray, str]:
        """The least collision-violating velocity (fallback QP), or zero if that fails too."""
        fb = build_fallback_qp(
            self._gammas, self._grads, lo, hi, barrier=self.barrier, out=self._fallback
        )
        if self._accel is not None:
            fill_collision_rows(self._gammas, self._grads, lo, hi, self.barrier, fb, *self._limited)
        self._fill_clearance(fb, lo, hi)
        fres = self._fallback_solver.solve(fb)
        if fres.found:
            return (
                StepStatus.FALLBACK,
                np.minimum(np.maximum(fres.x[: len(lo)], lo), hi),
                fres.status,
            )
        return StepStatus.ZERO, np.zeros(len(lo)), fres.status

    def _collision_ok(self, qdot: np.ndarray) -> bool:
        """Every collision row of the control QP holds at ``qdot`` (to the solver tolerance)."""
        tol = self._solver.tol
        if self._row_violation is not None:  # the same test in C++ (one call)
            return bool(self._row_violation(qdot) <= tol)
        u = self._qp.u
        for i, row in enumerate(self._C_rows):  # one dot per row; NaN fails
            if not float(np.dot(row, qdot)) - u[i] <= tol:
                return False
        return True

    # ------------------------------------------------------------------ step
    @_serialised
    def step(
        self, q: np.ndarray, xdot_des: np.ndarray, qdot_measured: np.ndarray | None = None
    ) -> StepResult:
        """Joint velocities for one control period.

        Args:
            q: (n_active,) measured joint positions [rad], scene order; up to
                ``q_tolerance`` past a limit it is clamped onto the limit.
            xdot_des: (n_arms, 3) desired linear velocities [m/s] of the task frames, world
                frame (or (n_arms, 6) twists [m/s, rad/s] with ``twist=True``); scaled down
                as a whole if an arm is faster than ``max_task_speed`` / ``max_task_rate``.
            qdot_measured: (n_active,) measured joint velocities [rad/s], or None: the
                acceleration and jerk bounds start from it instead of the last command (the
                previous acceleration stays the last command's).

        Returns:
            :class:`StepResult`; ``qdot`` is always inside the velocity box and comes with its
            ``status`` (never an unchecked solver output); q further than ``q_tolerance`` past
            a limit gives ``zero`` (q̇ = 0). With the limits on, ``qdot`` is also within the
            acceleration and jerk limits from the previous command unless
            ``limits_relaxed`` says otherwise (relaxed only where the limits and the
            collision rows cannot hold together: jerk first, then acceleration).

        Raises:
            JointVectorError: q has the wrong shape or is not finite.
            ControllerError: xdot_des has the wrong shape or is not finite.
        """
        t_start = time.perf_counter()
        q_clamped = 0.0
        native = self._native
        motion = self.motion
        level = 0  # relaxation of the limited box (0: none)
        if qdot_measured is not None:
            self._qdot_prev[...] = self._check_qdot(qdot_measured)
        if native is None or not native.valid(q):  # (compiled: the common case in C++)
            q, q_clamped = self._measured_q(q)
            if q_clamped > self.q_tolerance:
                self._check_xdot(xdot_des)  # a bad command is refused here too
                return self._stopped(q_clamped, t_start)
        lo, hi = self._lo, self._hi  # views of the QP box
        if native is None:  # (the compiled step computes the box)
            if motion is None:
                self.bounds(q, lo, hi)
            else:
                level = motion(q, self._qdot_prev, self._acc_prev, lo, hi)
        x = as_real_array(xdot_des, "xdot_des", ControllerError)
        if x.shape != self._xdot_shape:
            self._check_xdot(xdot_des)  # raises ControllerError
        qp = self._qp
        self._b[...] = x  # the task rows' right-hand side
        values = qp.b.tolist()
        if not math.isfinite(sum(values)):  # (NaN and ±inf propagate through the sum)
            self._check_xdot(xdot_des)  # raises ControllerError if x is not finite
        command_scale = 1.0
        if max(map(abs, values)) > self._x_small:
            command_scale = self._scale_command()
        timings = StepTimings()
        res: SolveResult | None = None
        if native is None:
            self._evaluate(q, timings)  # task Jacobians straight into the QP's A
            t1 = time.perf_counter()
            fill_collision_rows(self._gammas, self._grads, lo, hi, self.barrier, qp, *self._limited)
            self._fill_clearance(qp, lo, hi)
            timings.qp_update = time.perf_counter() - t1
        else:
            res = self._step_native(q, timings)
            if motion is not None:
                level = native.impl.relaxed
        t2 = time.perf_counter()
        n = self._q_shape[0]
        if not qp.finite:  # a model produced NaN/inf: no QP can be trusted, stop
            status, qdot, solver, iterations = StepStatus.ZERO, np.zeros(n), self._non_finite(), 0
            task_error = np.zeros(self._xdot_shape)
        else:
            if res is None:
                self._reset_after_jump(q)
                self._q_prev[...] = q
                res = self._solver.solve(qp)
            res, qdot, level = self._checked(q, res, level)
            status, qdot, solver = self._settled(res, qdot)
            iterations = res.iterations
            found = status == StepStatus.SOLVED
            task_error = (
                res.x[n:].reshape(self._xdot_shape) if found else np.zeros(self._xdot_shape)
            )
        return self._result(
            qdot, status, level, task_error, solver, iterations, timings, t_start, t2,
            command_scale, q_clamped,
        )  # fmt: skip

    def _checked(
        self,
        q: np.ndarray,
        res: SolveResult,
        level: int,
        solve: Callable[[], SolveResult] | None = None,
    ) -> tuple[SolveResult, np.ndarray, int]:
        """``res``'s velocity clipped into the box and checked against the collision rows;
        refused with the limits on, solved again (``solve``, default the control QP) with the
        box relaxed, jerk, then acceleration: safety first. Returns (the result, its clipped
        velocity, the relaxation level)."""
        lo, hi = self._lo, self._hi
        qdot = np.maximum(res.x[: len(lo)], lo)  # clipped into the box (one new array)
        np.minimum(qdot, hi, out=qdot)
        if res.found and not self._collision_ok(qdot):
            res.found = False
            res.status += " but the clipped velocity violates a collision row"
        if not res.found and self.motion is not None:
            level = 2
            for stage in (1, 2):
                res, qdot = self._relaxed_solve(q, stage, res, solve)
                if res.found:
                    break
        self.last_solve = res
        return res, qdot, level

    def _settled(self, res: SolveResult, qdot: np.ndarray) -> tuple[StepStatus, np.ndarray, str]:
        """(status, velocity, solver line): ``res``'s checked velocity if found, else the
        fallback's."""
        if res.found:
            return StepStatus.SOLVED, qdot, res.status
        status, qdot, fb_status = self._fallback_velocity(self._lo, self._hi)
        return status, qdot, f"{res.status}; fallback {fb_status}"

    def _non_finite(self) -> str:
        """Why a QP with ``finite`` false was not solved: the Γ or the distances."""
        finite = np.isfinite(self._gammas).all() and np.isfinite(self._grads).all()
        return f"non-finite {'d' if finite else 'Γ'}"

    def _result(
        self,
        qdot: np.ndarray,
        status: StepStatus,
        level: int,
        task_error: np.ndarray,
        solver: str,
        iterations: int,
        timings: StepTimings,
        t_start: float,
        t2: float,
        command_scale: float,
        q_clamped: float,
    ) -> StepResult:
        """The command becomes the previous one; ``colliding`` where a solved step is in
        contact; the timings closed; the :class:`StepResult` of :meth:`step` and
        :meth:`filter`."""
        relaxed = self._advance_state(qdot, status == StepStatus.SOLVED and level == 0)
        clearance = self._min_clearance()
        if clearance < 0.0 and status == StepStatus.SOLVED:  # in contact (a distance < 0)
            status = StepStatus.COLLIDING
        t3 = time.perf_counter()
        timings.solve += t3 - t2
        timings.total = t3 - t_start
        return StepResult(
            qdot=qdot,
            limits_relaxed=relaxed,
            status=status,
            gamma=self._gammas.copy(),
            timings=timings,
            task_error=task_error,
            solver=solver,
            iterations=iterations,
            clearance=clearance,
            near_pairs=self._near_state.count if self._near_state is not None else 0,
            command_scale=command_scale,
            q_clamped=q_clamped,
        )

    # ------------------------------------------------------------------ filter
    @_serialised
    def filter(
        self, q: np.ndarray, qdot_des: np.ndarray, qdot_measured: np.ndarray | None = None
    ) -> StepResult:
        """The safe joint velocity nearest a joint command (a safety filter for any command
        source: teleoperation, a learned policy, a joint-space controller).

        The same rows, box and statuses as :meth:`step` (Γ rows, clearance and near-field
        rows, velocity, position, acceleration and jerk limits, fallback, stop past a limit),
        with the objective ``½(q̇ − q̇_des)ᵀW(q̇ − q̇_des)`` instead of a task
        (:mod:`.joint_filter`): the least change in W's norm. A command that satisfies every
        row and lies in the box (the limits' box from the previous command included) is
        returned unchanged, bit for bit.

        Args:
            q: (n_active,) measured joint positions [rad], scene order (as in :meth:`step`).
            qdot_des: (n_active,) the joint command [rad/s], scene order; scaled down as a
                whole beyond :data:`~.joint_filter.COMMAND_RANGE` times the fastest velocity
                limit (``command_scale``).
            qdot_measured: as in :meth:`step`.

        Returns:
            :class:`StepResult` as :meth:`step`'s; ``task_error`` is ``qdot − qdot_des``
            (n_active,) (zero where the command was safe).

        Raises:
            JointVectorError: q has the wrong shape or is not finite.
            ControllerError: qdot_des has the wrong shape or is not finite.
        """
        t_start = time.perf_counter()
        native, motion = self._native, self.motion
        if qdot_measured is not None:
            self._qdot_prev[...] = self._check_qdot(qdot_measured)
        cmd, command_scale = self._joint_command(qdot_des)
        q_clamped = 0.0
        if native is None or not native.valid(q):
            q, q_clamped = self._measured_q(q)
            if q_clamped > self.q_tolerance:
                return self._stopped(q_clamped, t_start, joint=True)
        lo, hi, qp, filt = self._lo, self._hi, self._qp, self._filter
        timings = StepTimings()
        level = 0
        if native is None:
            if motion is None:
                self.bounds(q, lo, hi)
            else:
                level = motion(q, self._qdot_prev, self._acc_prev, lo, hi)
            self._evaluate(q, timings)
            t1 = time.perf_counter()
            fill_collision_rows(self._gammas, self._grads, lo, hi, self.barrier, qp, *self._limited)
            self._fill_clearance(qp, lo, hi)
            timings.qp_update = time.perf_counter() - t1
            code = 2 if qp.finite and filt.safe(cmd, self._C_qdot, qp.u, lo, hi) else 0
        else:
            code = self._filter_native(q, cmd, timings)
            if motion is not None:
                level = native.impl.relaxed
        t2 = time.perf_counter()
        n = self._q_shape[0]

        def solve() -> SolveResult:
            return filt.solve(cmd, self._C_qdot, qp.u, lo, hi)

        if not qp.finite:
            status, qdot, solver, iterations = StepStatus.ZERO, np.zeros(n), self._non_finite(), 0
        else:
            if code == 2:
                res = unchanged(cmd)
                qdot = cmd.copy()
                self.last_solve = res
            else:
                res = filt.native_result(native.impl) if code == 1 and native else solve()
                res, qdot, level = self._checked(q, res, level, solve)
            status, qdot, solver = self._settled(res, qdot)
            iterations = res.iterations
        return self._result(
            qdot, status, level, qdot - cmd, solver, iterations, timings, t_start, t2,
            command_scale, q_clamped,
        )  # fmt: skip

    def filter_position(
        self,
        q: np.ndarray,
        q_target: np.ndarray,
        time_constant: float = 0.1,
        qdot_measured: np.ndarray | None = None,
    ) -> StepResult:
        """:meth:`filter` of the joint command ``(q_target − q) / time_constant``: a target
        position that comes at a lower rate than the control period (a teleoperation leader
        arm, a policy at 10–50 Hz), approached as a first-order system of time constant
        ``time_constant`` [s] (at least the control period) within the same constraints.

        Raises:
            JointVectorError: q or q_target has the wrong shape, is not finite, or q_target
                lies outside the position limits.
            ControllerError: time_constant is not a positive number.
        """
        if not (isinstance(time_constant, (int, float)) and time_constant > 0):
            raise ControllerError(
                f"time_constant must be a positive number of seconds, got {time_constant!r}",
                time_constant,
            )
        target = self.scene.check_q(q_target)
        qv = as_real_array(q, "q", JointVectorError)
        if qv.shape != target.shape:
            self.scene.check_q(q)  # raises JointVectorError naming the shape
        return self.filter(q, (target - qv) / max(float(time_constant), self.dt), qdot_measured)

    def _joint_command(self, qdot_des) -> tuple[np.ndarray, float]:
        """The joint command checked (shape, finite) and scaled down as a whole where a
        component exceeds :func:`~.joint_filter.command_bound` (returns it and the factor)."""
        v = as_real_array(qdot_des, "qdot_des", ControllerError)
        if v.shape != self._q_shape:
            self._check_qdot(v, "qdot_des")  # raises, naming the shape
        top, bottom = float(v.max()), float(v.min())  # (NaN and ±inf show in one of them)
        if not (math.isfinite(top) and math.isfinite(bottom)):
            raise ControllerError("qdot_des is not finite", qdot_des)
        big = max(top, -bottom)
        if big <= self._command_bound:
            return v, 1.0
        scale = self._command_bound / big  # (the direction kept)
        return v * scale, scale

    def _filter_native(self, q: np.ndarray, cmd: np.ndarray, timings: StepTimings) -> int:
        """The compiled rows, box and filter solve at q (the clearance sources' rows filled in
        between); sets ``qp.finite``; returns -1 (not finite), 0 (not solved: solve in
        Python), 1 (solved), 2 (the command is safe as it is)."""
        native, qp = self._native, self._qp
        assert native is not None
        impl = native.impl
        cmd = np.ascontiguousarray(cmd, dtype=np.float64)
        if self._native_filter is None:  # an extension built before the filter: solve here
            qp.finite = self._evaluate_native(q)
            self._fill_clearance(qp, self._lo, self._hi, near=False)
            safe = qp.finite and self._filter.safe(cmd, self._C_qdot, qp.u, self._lo, self._hi)
            code = (2 if safe else 0) if qp.finite else -1
        elif not self.sources:  # one call (the near field's rows included)
            code = int(self._native_filter(q, cmd))
            if self.near_field is not None:
                self._near_state = self.near_field.sync_step()
            qp.finite = code >= 0
        else:
            qp.finite = self._evaluate_native(q)
            self._fill_clearance(qp, self._lo, self._hi, near=False)
            code = int(impl.filter_solve(cmd)) if qp.finite else -1
        timings.kinematics, timings.gamma, timings.qp_update, timings.solve = impl.timings
        return code

    def _measured_q(self, q) -> tuple[np.ndarray, float]:
        """The measured q checked, or clamped onto the limits it lies past (the distance past
        them: the caller stops beyond ``q_tolerance``); contiguous float64 for the compiled
        step."""
        q_clamped = 0.0
        try:
            q = self._check_q(q)
        except JointVectorError:
            q, q_clamped = self._clamp_q(q)  # raises for the shape and non-finite values
        if self._native is not None:
            q = np.ascontiguousarray(q, dtype=np.float64)
        return q, q_clamped

    def _relaxed_solve(
        self,
        q: np.ndarray,
        stage: int,
        failed: SolveResult,
        solve: Callable[[], SolveResult] | None = None,
    ) -> tuple[SolveResult, np.ndarray]:
        """The control QP (or ``solve``'s QP, on the same rows) again with the box of
        relaxation ``stage`` (1: no jerk bound, 2: no acceleration bound either) and the
        collision rows refilled for it; returns the checked result (the failed one's status
        prefixed) and its clipped velocity."""
        assert self.motion is not None
        lo, hi, qp = self._lo, self._hi, self._qp
        self.motion(q, self._qdot_prev, self._acc_prev, lo, hi, stage)
        fill_collision_rows(self._gammas, self._grads, lo, hi, self.barrier, qp, *self._limited)
        self._fill_clearance(qp, lo, hi)
        res = self._solver.solve(qp) if solve is None else solve()
        qdot = np.minimum(np.maximum(res.x[: len(lo)], lo), hi)
        if res.found and not self._collision_ok(qdot):
            res.found = False
            res.status += " but the clipped velocity violates a collision row"
        res.status = f"{failed.status}; without the {RELAXED[stage]} limit: {res.status}"
        res.iterations += failed.iterations
        self.last_solve = res
        return res, qdot

    def _advance_state(self, qdot: np.ndarray, boxed: bool = False) -> str:
        """The returned command becomes the previous one (q̇ₚ, aₚ); returns which limits it
        breaks (``StepResult.limits_relaxed``; always ``""`` with the limits off, and when
        ``boxed``: the command lies in an unrelaxed limited box, within the limits by
        construction)."""
        prev, acc = self._qdot_prev, self._acc_prev
        relaxed = "" if self.motion is None or boxed else self.motion.broken(qdot, prev, acc)
        np.subtract(qdot, prev, out=acc)
        acc /= self.dt
        prev[...] = qdot
        return relaxed

    def _step_native(self, q: np.ndarray, timings: StepTimings) -> SolveResult | None:
        """The compiled part of the step: velocity box, kinematics, Γ rows into the shared QP
        and, without clearance sources, the solve in the same call (else the sources' rows are
        filled here and the caller solves). Sets ``qp.finite``; returns the checked solve
        result, or None if the caller is to solve (or not: ``qp.finite`` false)."""
        native, solver, qp = self._native, self._solver, self._qp
        assert native is not None and isinstance(solver, NativeQPSolver)
        impl = native.impl
        nf = self.near_field
        if not self.sources:  # one call (near field included); the jump rule is applied in C++
            code = impl.step(q, not solver._ready)
            if nf is not None:
                self._near_state = nf.sync_step()
            timings.kinematics, timings.gamma, timings.qp_update, timings.solve = impl.timings
            qp.finite = code >= 0
            return solver.finish(code == 1) if qp.finite else None
        self._reset_after_jump(q)
        warm = solver._ready
        qp.finite = self._evaluate_native(q)
        self._fill_clearance(qp, self._lo, self._hi, near=False)
        if qp.finite:
            impl.solve()
        timings.kinematics, timings.gamma, timings.qp_update, solve = impl.timings
        if not qp.finite:
            return None
        self._q_prev[...] = q
        res = solver.finish(warm)
        timings.solve = solve
        return res

    def _evaluate_native(self, q: np.ndarray) -> bool:
        """The compiled kinematics, Γ rows and near-field rows at q, then the clearance
        sources' values; returns whether the compiled evaluation is finite."""
        assert self._native is not None
        finite = bool(self._native.impl.evaluate(q))  # (the near field's rows included)
        if self.near_field is not None:
            self._near_state = self.near_field.sync_step()
        self._evaluate_sources(q)
        return finite

    def _reset_after_jump(self, q: np.ndarray) -> None:
        """Drop the warm start when q is more than ``_q_jump`` from the last solve's q (or
        that q is unknown: NaN)."""
        if not float(np.max(np.abs(q - self._q_prev))) <= self._q_jump:
            self._solver.reset()

    def _scale_command(self) -> float:
        """Scale the command in the QP's b (finite, some component large) so that no arm's
        linear speed exceeds ``max_task_speed`` nor its angular speed ``max_task_rate``;
        returns the factor (1.0: unchanged). Norms are taken of the command divided by its
        largest component, so that 1e308 does not overflow."""
        b = self._b
        big = float(np.max(np.abs(b)))
        unit = b / big  # speed = big · ‖unit‖, never formed (it may exceed the float range)
        scale = 1.0
        speed = float(np.max(np.linalg.norm(unit[:, :3], axis=1)))
        if speed > 0:
            scale = min(scale, self.max_task_speed / big / speed)
        if self.twist:
            rate = float(np.max(np.linalg.norm(unit[:, 3:], axis=1)))
            if rate > 0:
                scale = min(scale, self.max_task_rate / big / rate)
        if scale < 1.0:
            b *= scale
        return scale

    def _stopped(self, q_clamped: float, t_start: float, joint: bool = False) -> StepResult:
        """The result for a q too far past a limit to be trusted: q̇ = 0, Γ not evaluated
        (``joint``: of :meth:`filter`, whose task error is per joint)."""
        timings = StepTimings()
        qdot = np.zeros(self._q_shape[0])
        relaxed = self._advance_state(qdot)
        timings.total = time.perf_counter() - t_start
        return StepResult(
            qdot=qdot,
            limits_relaxed=relaxed,
            status=StepStatus.ZERO,
            gamma=np.full(len(self.models), np.nan),
            timings=timings,
            task_error=np.zeros(self._q_shape if joint else self._xdot_shape),
            solver=f"q {q_clamped:.3g} past a position limit, beyond the limit tolerance "
            f"{self.q_tolerance:g}",
            q_clamped=q_clamped,
        )
