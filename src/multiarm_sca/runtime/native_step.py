"""The compiled kinematics and control step (optional): ``Kinematics`` and ``Step`` of the
extension ``multiarm_sca_native`` (``cpp/include/multiarm_sca/{kinematics,step}.hpp``).

:func:`kinematic_tree` extracts from a scene's Pinocchio model what the C++ forward kinematics
needs (joint parents, placements, axes, the key-point and task frames, the base frame); scenes
whose joints are not all one-degree-of-freedom revolute or prismatic joints are not supported
(:class:`Unsupported` names the joint), and then everything stays in Python.

:class:`NativeKinematics` gives φ(q), ∂φ/∂q and the task frames as
:class:`~multiarm_sca.scene.kinematics.Kinematics` does; :class:`NativeStep` runs the velocity
box, the kinematics, Γ and ∇Γ of every model and the control QP (the same matrices as
:func:`~multiarm_sca.runtime.qp.build_qp`) in one call, solved with proxsuite's C++ dense
solver; :class:`NativeQPSolver` is its solver with the interface and the acceptance rule of
:class:`~multiarm_sca.runtime.solver.DenseQPSolver` (a solution is used only if proxsuite says
solved, x is finite and the primal residual is within ``tol``; a refused warm-started solve is
retried once from scratch).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.runtime import native
from multiarm_sca.runtime.solver import SolveResult, acceptance, retried
from multiarm_sca.scene import Scene

#: proxsuite's QPSolverOutput names by value (``proxsuite/proxqp/status.hpp``)
STATUS_NAMES = (
    "PROXQP_SOLVED",
    "PROXQP_MAX_ITER_REACHED",
    "PROXQP_PRIMAL_INFEASIBLE",
    "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE",
    "PROXQP_DUAL_INFEASIBLE",
    "PROXQP_NOT_RUN",
)
_EMPTY = np.zeros(0)
#: Pinocchio joint types of one degree of freedom along a coordinate axis
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


class Unsupported(Exception):
    """The compiled step cannot run this configuration (the message says why)."""


def step_available() -> bool:
    """Whether the extension is built with the kinematics and the control step."""
    return native.available() and hasattr(native.module(), "Step")


def _se3(M) -> np.ndarray:
    return np.concatenate([np.asarray(M.rotation).ravel(), np.asarray(M.translation)])


def _joint(joint) -> tuple[int, tuple[float, ...]]:
    """(kind: 0 revolute, 1 prismatic; unit axis) of a Pinocchio joint model, or
    :class:`Unsupported`."""
    name = joint.shortname()
    if joint.nq != 1 or joint.nv != 1:
        raise Unsupported(f"joint type {name} has {joint.nq} configuration variables")
    for prefix, kind in (("JointModelR", 0), ("JointModelP", 1)):
        if name in (prefix + "X", prefix + "Y", prefix + "Z"):
            return kind, _AXES[name[-1]]
    for full, kind in (("JointModelRevoluteUnaligned", 0), ("JointModelPrismaticUnaligned", 1)):
        if name == full:
            axis = np.asarray(joint.extract().axis, dtype=float)
            return kind, tuple(axis / np.linalg.norm(axis))
    raise Unsupported(f"joint type {name} is not a revolute or prismatic joint")


def kinematic_tree(scene: Scene) -> dict[str, Any]:
    """The arrays of the C++ ``KinematicTree`` of ``scene`` (keyword arguments of
    ``multiarm_sca_native.Kinematics``).

    Raises:
        Unsupported: a joint that is not a one-degree-of-freedom revolute or prismatic joint.
    """
    model = scene.model
    if model.nq != scene.n_active or model.nv != scene.n_active:
        raise Unsupported(f"the model has nq={model.nq}, nv={model.nv} for {scene.n_active} joints")
    nj = model.njoints - 1
    kinds, axes = [], []
    for j in range(1, nj + 1):
        kind, axis = _joint(model.joints[j])
        kinds.append(kind)
        axes.append(axis)
    inverse = scene.order.inverse  # scene index of each Pinocchio configuration index
    kp = scene.key_points
    fids = np.concatenate([kp.frame_ids, kp.task_frame_ids])
    frames = [model.frames[int(f)] for f in fids]
    base = np.concatenate([np.asarray(kp.base_rotation).ravel(), kp.base_translation])
    return {
        "parent": np.array([model.parents[j] for j in range(1, nj + 1)], dtype=np.int64),
        "kind": np.array(kinds, dtype=np.int64),
        "axis": np.array(axes, dtype=float).ravel(),
        "placement": np.concatenate([_se3(model.jointPlacements[j]) for j in range(1, nj + 1)]),
        "q_index": np.array(
            [inverse[model.joints[j].idx_q] for j in range(1, nj + 1)], dtype=np.int64
        ),
        "frame_joint": np.array([f.parentJoint for f in frames], dtype=np.int64),
        "frame_placement": np.concatenate([_se3(f.placement) for f in frames]),
        "n_points": int(kp.n_points),
        "base": base,
    }


#: format name of the step scene file (:func:`save_step_scene`)
STEP_SCENE_FORMAT = "multiarm-sca-step-scene"


def save_step_scene(scene: Scene, path: str | Path) -> Path:
    """Write what a C++ controller needs of ``scene`` besides its models: the kinematic tree
    (:func:`kinematic_tree`), the joint limits and velocity limits, the scene fingerprint
    (``read_step_scene`` in ``cpp/include/multiarm_sca/kinematics.hpp`` reads it).

    Raises:
        Unsupported: the scene's joints are not supported.
    """
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in kinematic_tree(scene).items()}
    arrays.update(
        format=np.array(STEP_SCENE_FORMAT), format_version=np.array(1, dtype=np.int64),
        scene_fingerprint=np.array(scene.fingerprint), lower=np.asarray(scene.lower, float),
        upper=np.asarray(scene.upper, float),
        velocity=np.asarray(scene.velocity_limit, float),
    )  # fmt: skip
    from multiarm_sca.files import write_npz

    return write_npz(Path(path), arrays)


class NativeKinematics:
    """φ(q), ∂φ/∂q and the task frames of one scene in C++ (the getters of
    :class:`~multiarm_sca.scene.kinematics.Kinematics`; buffers inside, not thread-safe).

    Raises:
        Unsupported: the scene has joints the C++ kinematics does not model.
        ImportError: the extension is not built with the kinematics.
    """

    def __init__(self, scene: Scene):
        if not step_available():
            raise ImportError("multiarm_sca_native is not built with the kinematics")
        self.scene = scene
        self.tree = kinematic_tree(scene)
        self.impl: Any = native.module().Kinematics(**self.tree)
        self._n_arms = len(scene.arms)

    def update(self, q: np.ndarray, jacobians: bool = False) -> None:
        """Forward kinematics at q (n_active,) in scene order (unchecked)."""
        self.impl.update(np.ascontiguousarray(q, dtype=np.float64), jacobians)

    def features(self) -> np.ndarray:
        """φ (n_features,) [m] in the first arm's base frame (a view the next update
        overwrites)."""
        return self.impl.features()

    def feature_jacobian(self) -> np.ndarray:
        """∂φ/∂q (n_features, n_active), scene order (a view)."""
        return self.impl.feature_jacobian()

    def task_positions(self) -> np.ndarray:
        """Task-frame origins (n_arms, 3) [m, world] (a copy)."""
        return self.impl.task_positions()

    def task_jacobians(self, twist: bool = False) -> np.ndarray:
        """Task-frame Jacobians (n_arms, 3 or 6, n_active), world axes (a new array)."""
        rows = 6 if twist else 3
        out = np.empty((self._n_arms * rows, self.scene.n_active))
        self.impl.task_jacobian_into(out, twist)
        return out.reshape(self._n_arms, rows, -1)


def checked_kinematics(scene: Scene) -> Any:
    """The compiled ``Kinematics`` of ``scene`` with the scene's joint limits, for the calls
    that check q in C++ (the scene's rule, its numbers).

    Raises:
        Unsupported: the scene has joints the C++ kinematics does not model.
        ImportError: the extension is not built with the kinematics.
    """
    impl = NativeKinematics(scene).impl
    impl.set_limits(scene.limits._mid, scene.limits._half)
    return impl


class NativeQPSolver:
    """The QP solve of a :class:`NativeStep`, with the interface and acceptance rule of
    :class:`~multiarm_sca.runtime.solver.DenseQPSolver` (``solve(qp)`` solves the step's own
    QP, which ``qp`` must view)."""

    def __init__(
        self,
        step: Any,
        n: int,
        tol: float,
        keep_duals: bool,
        eps_abs: float,
        max_iter: int,
        diagonal_hessian: bool,
    ):
        self._step = step
        self.n = n
        self.eps_abs, self.max_iter = eps_abs, max_iter
        self.diagonal_hessian = diagonal_hessian
        self.tol = tol
        self.keep_duals = keep_duals
        self._ready = False

    def reset(self) -> None:
        """Forget the warm start (the next solve starts on a new proxsuite object)."""
        self._step.reset()
        self._ready = False

    def solve(self, qp: Any = None, update_hessian: bool = False) -> SolveResult:
        """Solve the step's QP (warm started unless reset); refused warm solves are retried
        once from scratch, as :meth:`DenseQPSolver.solve`."""
        if update_hessian:
            self.reset()
        warm = self._ready
        self._step.solve()
        return self.finish(warm)

    def finish(self, warm: bool) -> SolveResult:
        """The result of the solve the step just ran (``warm``: from the previous solution),
        retried once from scratch if a warm-started solve is refused."""
        return retried(warm, self.result(), self._solve_again)  # (result() resets if refused)

    def _solve_again(self) -> SolveResult:
        self._step.solve()
        return self.result()

    def result(self) -> SolveResult:
        """The :class:`SolveResult` of the step's last solve (refused: the warm start is
        dropped)."""
        step = self._step
        code = int(step.status)
        x = step.x.copy()
        name = STATUS_NAMES[code] if 0 <= code < len(STATUS_NAMES) else f"error: {step.error}"
        found, violation, name = acceptance(
            code == 0, name, x, float(step.primal_residual), self.tol
        )
        if found:
            self._ready = True
        else:
            self.reset()
        if self.keep_duals:
            y, z = step.duals()
        else:
            y = z = _EMPTY
        return SolveResult(found, x, y, z, name, int(step.iterations), violation)


class NativeStep:
    """The compiled control step of one controller: its QP buffers are numpy views of the C++
    memory (:attr:`qp_arrays`), so that the controller's Python code (command, clearance rows,
    checks, fallback) reads and writes the same QP.

    Args:
        scene: the scene.
        evaluators: the compiled evaluators (``multiarm_sca_native.Evaluator``) of the models.
        float32: per model, whether it evaluates in float32 (the model's precision rule).
        lower, upper, velocity, kappa: (n,) the velocity box's data (``VelocityBounds``).
        barrier: the :class:`~multiarm_sca.runtime.barrier.BarrierSettings`.
        twist: 6 task rows per arm.
        extra_rows: inequality rows after the Γ rows (filled in Python).
        eps_abs, max_iter, diagonal_hessian: the solver's settings.
        motion: the controller's :class:`~multiarm_sca.runtime.limits.MotionLimits` (the
            acceleration and jerk bounds, computed in C++ from :attr:`qdot_prev` and
            ``acc_prev``), or None (limits off).

    Raises:
        Unsupported: the scene's joints are not supported.
    """

    def __init__(
        self,
        scene: Scene,
        evaluators: list[Any],
        float32: list[bool],
        lower: np.ndarray,
        upper: np.ndarray,
        velocity: np.ndarray,
        kappa: np.ndarray,
        barrier: Any,
        twist: bool,
        extra_rows: int,
        eps_abs: float,
        max_iter: int,
        diagonal_hessian: bool,
        motion: Any = None,
    ):
        if not step_available():
            raise Unsupported("multiarm_sca_native is not built with the control step")
        mod = native.module()
        kin = checked_kinematics(scene)

        def vec(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a, dtype=np.float64)

        empty = np.zeros(0)
        try:
            self.impl: Any = mod.Step(
                kin, evaluators, [bool(f) for f in float32], float(barrier.k),
                float(barrier.delta), float(barrier.push_fraction), vec(lower), vec(upper),
                vec(velocity), vec(kappa), bool(twist), int(extra_rows), float(eps_abs),
                int(max_iter), bool(diagonal_hessian),
                vec(motion.acceleration) if motion is not None else empty,
                vec(motion.jerk) if motion is not None else empty,
                float(motion.dt) if motion is not None else 0.0, float(barrier.brake),
            )  # fmt: skip
        except TypeError:
            raise Unsupported(
                "the extension was built without the acceleration and jerk limits"
            ) from None
        s = self.impl
        #: the previous command and its acceleration the box starts from (views, n)
        self.qdot_prev = s.qdot_prev
        self.acc_prev = s.acc_prev
        #: views of the QP, the Γ values and gradients (p, n) and the solution
        self.qp_arrays = {
            k: getattr(s, k) for k in ("H", "g", "A", "b", "C", "l", "u", "l_box", "u_box")
        }
        self.gammas = s.gammas
        self.grads = s.grads
        self.x = s.x

    def valid(self, q: Any) -> bool:
        """Whether q is a C-contiguous float64 vector within the scene's limits (the common
        case, decided in C++; anything else is for the scene's own check)."""
        try:
            return bool(self.impl.within(q))
        except TypeError:
            return False
