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

Statuses: ``solved`` (the control QP, verified); ``fallback`` (the control QP failed or was
infeasible, e.g. two models demanding opposite motions: the velocity of the fallback QP, which
violates the collision constraints least and ignores the task); ``zero`` (the fallback failed
too, or a model returned a non-finite Γ: q̇ = 0, which is always inside the velocity box).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from multiarm_sca.runtime.barrier import BarrierSettings
from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.gamma import GammaModel, check_precision
from multiarm_sca.runtime.limits import VelocityBounds
from multiarm_sca.runtime.qp import ControlQP, build_fallback_qp, build_qp, fill_collision_rows
from multiarm_sca.runtime.solver import DenseQPSolver, SolveResult, is_diagonal
from multiarm_sca.scene import Scene


class StepStatus(str, Enum):
    """How the returned velocity was obtained (compare with strings: ``status == "solved"``)."""

    SOLVED = "solved"
    FALLBACK = "fallback"
    ZERO = "zero"

    def __str__(self) -> str:
        return self.value


@dataclass(slots=True)
class StepTimings:
    """Wall-clock durations of one step [s]."""

    kinematics: float = 0.0  # φ, ∂φ/∂q and task Jacobians (one FK pass)
    gamma: float = 0.0  # Γ and ∇Γ of every model (chain rule included)
    qp_update: float = 0.0  # velocity box, collision bounds, QP matrices
    solve: float = 0.0  # proxsuite (and the fallback, if used)
    total: float = 0.0


@dataclass(slots=True)
class StepResult:
    """Result of :meth:`SelfCollisionController.step`.

    Attributes:
        qdot: (n_active,) joint velocities [rad/s], scene order; always inside the velocity box.
        status: :class:`StepStatus` (``solved`` / ``fallback`` / ``zero``).
        gamma: (n_models,) Γᵢ(q) of the models at the input q (in the controller's precision).
        timings: :class:`StepTimings`.
        task_error: (n_arms, 3 or 6) slack ``J q̇ − ẋ_des`` (zeros unless ``solved``).
        solver: proxsuite status of the control QP (and of the fallback, if used).
        iterations: proxsuite iterations of the control QP.
    """

    qdot: np.ndarray
    status: StepStatus
    gamma: np.ndarray
    timings: StepTimings = field(default_factory=StepTimings)
    task_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solver: str = ""
    iterations: int = 0

    @property
    def ok(self) -> bool:
        """True if the control QP was solved (the task was tracked as well as allowed)."""
        return self.status == StepStatus.SOLVED


class SelfCollisionController:
    """QP controller that tracks task-frame velocities of every arm under self-collision,
    joint-velocity and joint-position constraints.

    Args:
        scene: the scene.
        models: Γ models of this scene (typically one per arm pair).
        dt: control period [s] (position-limit shaping and the ``k·dt < 1`` check).
        k: barrier gain [1/s] of ``−∇Γᵀq̇ ≤ k·log(Γ − 1)``.
        delta: tangent continuation of the log below ``Γ − 1 = delta``.
        push_fraction: η, cap of the demanded rate as a fraction of the box's best rate.
        weights: joint-velocity weight W (scalar, (n,) or (n, n)).
        rho: task-slack weight ρ.
        twist: track full twists (xdot_des (n_arms, 6): linear then angular velocity, world
            frame, at the task-frame origin) instead of linear velocities (n_arms, 3).
        velocity_scale: fraction of the URDF velocity limits used as the velocity box.
        limit_margin: distance [rad] to a position limit where the box starts shrinking.
        limit_gain: fraction of the remaining distance to a limit one step may cover.
        eps_abs: proxsuite absolute tolerance.
        tol: accepted primal residual of a solution.
        keep_duals: keep the QP multipliers in ``last_solve`` (KKT checks; slightly slower).
        precision: of the models' Γ and ∇Γ in the step (``"float32"``, the default: within
            about 1e-4 of float64 at a third less time, see :mod:`.gamma`; or ``"float64"``).
            ``StepResult.gamma`` holds these values.
    """

    def __init__(
        self,
        scene: Scene,
        models: Sequence[GammaModel],
        dt: float = 0.002,
        *,
        k: float = 10.0,
        delta: float = 0.05,
        push_fraction: float = 0.5,
        weights: np.ndarray | float = 1e-3,
        rho: float = 1.0,
        twist: bool = False,
        velocity_scale: float = 1.0,
        limit_margin: float = 0.1,
        limit_gain: float = 0.5,
        eps_abs: float = 1e-9,
        tol: float = 1e-6,
        keep_duals: bool = False,
        precision: str = "float32",
    ):
        if not (math.isfinite(dt) and dt > 0):
            raise ControllerError(f"dt must be > 0 [s], got {dt}", dt)
        if k * dt >= 1:
            raise ControllerError(
                f"k·dt = {k * dt:g} must be < 1 for the discrete barrier (k={k}, dt={dt})", k
            )
        if not (0 < velocity_scale <= 1):
            raise ControllerError(f"velocity_scale must be in (0, 1], got {velocity_scale}")
        if not rho > 0:
            raise ControllerError(f"rho must be > 0, got {rho}", rho)
        for i, m in enumerate(models):
            if not isinstance(m, GammaModel):
                raise ControllerError(f"model {i} is a {type(m).__name__}, not a GammaModel", m)
            if m.scene.fingerprint != scene.fingerprint:
                raise ControllerError(
                    f"model {i} ({m.arms[0]}-{m.arms[1]}) belongs to scene '{m.scene.name}', "
                    f"not to '{scene.name}'",
                    m,
                )
        try:
            self.precision = check_precision(precision)
            self.barrier = BarrierSettings(k=k, delta=delta, push_fraction=push_fraction)
            self.bounds = VelocityBounds(
                scene.lower, scene.upper, velocity_scale * scene.velocity_limit, dt,
                margin=limit_margin, gain=limit_gain,
            )  # fmt: skip
        except ValueError as exc:
            raise ControllerError(str(exc)) from None
        self.scene = scene
        self.models = list(models)
        self.dt = float(dt)
        self.twist = bool(twist)
        self.weights = weights
        self.rho = float(rho)
        n = scene.n_active
        n_arms = len(scene.arms)
        self.task_dim = 6 if twist else 3
        self.n_task = n_arms * self.task_dim
        p = len(self.models)
        self._kin = scene.kinematics()
        self._gammas = np.zeros(p)
        self._grads = np.zeros((p, n))
        try:
            self._qp = build_qp(
                np.zeros((self.n_task, n)), np.zeros(self.n_task), self._gammas, self._grads,
                np.zeros(n), np.zeros(n), weights=weights, rho=rho, barrier=self.barrier,
            )  # fmt: skip
            self._fallback = build_fallback_qp(
                self._gammas, self._grads, np.zeros(n), np.zeros(n), weights=weights,
                barrier=self.barrier,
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
        self._solver = DenseQPSolver(
            self._qp.n, self._qp.n_eq, self._qp.n_in, eps_abs, tol=tol, keep_duals=keep_duals,
            diagonal_hessian=diagonal,
        )  # fmt: skip
        self._fallback_solver = DenseQPSolver(
            self._fallback.n, 0, self._fallback.n_in, eps_abs, tol=tol, keep_duals=keep_duals,
            diagonal_hessian=diagonal,
        )  # fmt: skip
        self.last_solve: SolveResult | None = None

    def reset(self) -> None:
        """Drop the warm start (call between episodes): the next step solves from scratch."""
        self._solver.reset()
        self._fallback_solver.reset()
        self.last_solve = None

    # ------------------------------------------------------------------ inputs
    def _check_xdot(self, xdot_des) -> np.ndarray:
        x = np.asarray(xdot_des, dtype=float)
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
        buffers; returns J_task (m, n) (the view of A)."""
        t0 = time.perf_counter()
        phi, jac = self._kin.features_and_jacobian(q)
        self._task_into(self._A_qdot, self.twist)
        t1 = time.perf_counter()
        gammas, precision = self._gammas, self.precision
        for i, (model, grad) in enumerate(self._evaluators):
            gammas[i] = model.gamma_and_grad_from_features(phi, jac, grad, precision)[0]
        timings.kinematics = t1 - t0
        timings.gamma = time.perf_counter() - t1
        return self._A_qdot

    def velocity_box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q̇_min, q̇_max) at q [rad/s] (new arrays; checks q)."""
        return self._box(self.scene.check_q(q))

    def _box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.empty_like(q), np.empty_like(q)
        self.bounds(q, lo, hi)
        return lo, hi

    def build_qp(self, q: np.ndarray, xdot_des: np.ndarray) -> ControlQP:
        """The control QP at (q, ẋ_des) (a new object, for inspection; checks its inputs)."""
        q = self.scene.check_q(q)
        x = self._check_xdot(xdot_des)
        jt = self._evaluate(q, StepTimings()).copy()
        lo, hi = self._box(q)
        return build_qp(
            jt, x.ravel(), self._gammas.copy(), self._grads.copy(), lo, hi,
            weights=self.weights, rho=self.rho, barrier=self.barrier,
        )  # fmt: skip

    def build_fallback_qp(self, q: np.ndarray) -> ControlQP:
        """The fallback QP at q (a new object, for inspection)."""
        q = self.scene.check_q(q)
        self._evaluate(q, StepTimings())
        lo, hi = self._box(q)
        return build_fallback_qp(
            self._gammas.copy(), self._grads.copy(), lo, hi, weights=self.weights,
            barrier=self.barrier,
        )  # fmt: skip

    def _fallback_velocity(
        self, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[StepStatus, np.ndarray, str]:
        """The least collision-violating velocity (fallback QP), or zero if that fails too."""
        fb = build_fallback_qp(
            self._gammas, self._grads, lo, hi, barrier=self.barrier, out=self._fallback
        )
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
        u = self._qp.u
        for i, row in enumerate(self._C_rows):  # one dot per row; NaN fails
            if not float(np.dot(row, qdot)) - u[i] <= tol:
                return False
        return True

    # ------------------------------------------------------------------ step
    def step(self, q: np.ndarray, xdot_des: np.ndarray) -> StepResult:
        """Joint velocities for one control period.

        Args:
            q: (n_active,) joint positions [rad], scene order, inside the limits.
            xdot_des: (n_arms, 3) desired linear velocities [m/s] of the task frames, world
                frame (or (n_arms, 6) twists [m/s, rad/s] with ``twist=True``).

        Returns:
            :class:`StepResult`; ``qdot`` is always inside the velocity box and comes with its
            ``status`` (never an unchecked solver output).

        Raises:
            JointVectorError: q has the wrong shape, is not finite or is out of the limits.
            ControllerError: xdot_des has the wrong shape or is not finite.
        """
        t_start = time.perf_counter()
        q = np.asarray(q, dtype=float)
        lo, hi = self._lo, self._hi  # views of the QP box
        # the velocity box needs the distances to the limits: it also validates q
        if q.shape != self._q_shape or not self.bounds(q, lo, hi):
            self.scene.check_q(q)  # raises JointVectorError naming the joint
        x = np.asarray(xdot_des, dtype=float)
        if x.shape != self._xdot_shape:
            self._check_xdot(xdot_des)  # raises ControllerError
        qp = self._qp
        self._b[...] = x  # the task rows' right-hand side
        if not math.isfinite(sum(qp.b.tolist())):  # (NaN and ±inf propagate through the sum)
            self._check_xdot(xdot_des)  # raises ControllerError if x is not finite
        timings = StepTimings()
        self._evaluate(q, timings)  # task Jacobians straight into the QP's A
        t1 = time.perf_counter()
        n = self._q_shape[0]
        fill_collision_rows(self._gammas, self._grads, lo, hi, self.barrier, qp)
        t2 = time.perf_counter()
        timings.qp_update = t2 - t1
        if not qp.finite:  # a model produced NaN/inf: no QP can be trusted, stop
            status, qdot, solver, iterations = StepStatus.ZERO, np.zeros(n), "non-finite Γ", 0
            task_error = np.zeros(self._xdot_shape)
        else:
            res = self._solver.solve(qp)
            self.last_solve = res
            iterations = res.iterations
            qdot = np.minimum(np.maximum(res.x[:n], lo), hi)
            if res.found and not self._collision_ok(qdot):
                res.found = False
                res.status += " but the clipped velocity violates a collision row"
            if res.found:
                status = StepStatus.SOLVED
                task_error = res.x[n:].reshape(self._xdot_shape)
                solver = res.status
            else:
                status, qdot, fb_status = self._fallback_velocity(lo, hi)
                solver = f"{res.status}; fallback {fb_status}"
                task_error = np.zeros(self._xdot_shape)
        t3 = time.perf_counter()
        timings.solve = t3 - t2
        timings.total = t3 - t_start
        return StepResult(
            qdot=qdot,
            status=status,
            gamma=self._gammas.copy(),
            timings=timings,
            task_error=task_error,
            solver=solver,
            iterations=iterations,
        )
