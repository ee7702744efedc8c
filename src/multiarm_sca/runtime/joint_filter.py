"""The joint-command filter's QP: the safe joint velocity nearest a joint command.

``SelfCollisionController.filter`` (:mod:`multiarm_sca.runtime.controller`) evaluates the
same rows and box as a step (Γ rows, clearance and near-field rows, the velocity, position,
acceleration and jerk box) and, instead of a task, takes a joint command q̇_d::

    min_q̇  ½ (q̇ − q̇_d)ᵀ W̄ (q̇ − q̇_d)    s.t.  C q̇ ≤ u,   q̇_min ≤ q̇ ≤ q̇_max

with W̄ = W / mean(Wⱼⱼ) (W the controller's joint weights: the least change in W's norm; the
scale does not change the solution, the normalisation keeps the solver's tolerances in
rad/s). Where q̇_d already satisfies every row and lies in the box it is returned unchanged,
bit for bit (:meth:`FilterQP.safe`); the collision invariants are then those of the step
(:mod:`.barrier`), since they come from the rows alone, whatever the objective.
"""

from __future__ import annotations

import numpy as np

from multiarm_sca.runtime.qp import ControlQP
from multiarm_sca.runtime.solver import DenseQPSolver, SolveResult, acceptance, is_diagonal

_EMPTY = np.zeros(0)

#: a joint command whose largest component exceeds this many times the fastest joint's
#: velocity limit is scaled down (as a whole) before the QP: beyond it the command carries no
#: information the box does not remove, and 1e308 would overflow the objective
COMMAND_RANGE = 10.0


class FilterQP:
    """The filter QP of one controller (its own proxsuite solver; the rows are copied from the
    step's QP before each solve).

    Args:
        weights: (n, n) the controller's joint weights W (symmetric positive definite).
        n_in: the step QP's number of rows.
        eps_abs, tol, max_iter: the solver's settings (those of the step's solver).
    """

    def __init__(
        self, weights: np.ndarray, n_in: int, eps_abs: float, tol: float, max_iter: int = 100
    ):
        n = weights.shape[0]
        self.n = n
        self.qp = ControlQP.allocate(n, 0, 0, n_in)
        self.qp.H[...] = weights / float(np.mean(np.diag(weights)))
        self.tol = tol
        self.solver = DenseQPSolver(
            n, 0, n_in, eps_abs, max_iter=max_iter, tol=tol, keep_duals=False,
            diagonal_hessian=is_diagonal(self.qp.H), duality_gap=True, warm_start=False,
        )  # fmt: skip

    @staticmethod
    def safe(cmd: np.ndarray, C: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Whether ``cmd`` lies in the box [lo, hi] and satisfies every row ``C cmd ≤ u``
        (exactly: no tolerance; NaN fails)."""
        if not (bool(np.all(lo <= cmd)) and bool(np.all(cmd <= hi))):
            return False
        return not len(u) or bool(np.all(C @ cmd <= u))

    def solve(
        self, cmd: np.ndarray, C: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> SolveResult:
        """The filter QP with the rows (C, u) and the box [lo, hi] (copied in), from scratch:
        no initial guess (a warm start from the previous result passed the residuals on the
        bound of a box that moved: the command never ramped up), the duality gap checked."""
        qp = self.qp
        np.matmul(qp.H, cmd, out=qp.g)
        qp.g *= -1.0
        qp.C[...] = C
        qp.u[...] = u
        qp.l_box[...] = lo
        qp.u_box[...] = hi
        return self.solver.solve(qp, update_hessian=True)

    def native_result(self, impl) -> SolveResult:
        """The :class:`SolveResult` of the compiled step's dual active-set filter solve."""
        x = np.array(impl.x[: self.n])
        found, violation, name = acceptance(
            True, "solved (dual active set)", x, float(impl.primal_residual), self.tol
        )
        return SolveResult(found, x, _EMPTY, _EMPTY, name, int(impl.iterations), violation)


def unchanged(cmd: np.ndarray) -> SolveResult:
    """The result of a command that is safe as it is (returned unchanged)."""
    return SolveResult(True, cmd, _EMPTY, _EMPTY, "command safe (unchanged)", 0, 0.0)


def command_bound(velocity_limit: np.ndarray) -> float:
    """The largest joint command component [rad/s] the filter takes as it is (beyond, the
    command is scaled down as a whole)."""
    return COMMAND_RANGE * float(np.max(velocity_limit, initial=0.0))
