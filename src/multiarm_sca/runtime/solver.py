"""Solve a :class:`~multiarm_sca.runtime.qp.ControlQP` with proxsuite's dense ProxQP, built once
and updated in place each step (warm start from the previous solution, native box constraints).

A solution is accepted only if proxsuite reports ``PROXQP_SOLVED``, x is finite and the
primal residual (every constraint, box included, infinity norm) is at most ``tol``; anything
else is returned with ``found = False`` (the caller decides the fallback). Never trust ``x``
without ``found``. (The controller re-checks the collision rows on the velocity it returns.)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from proxsuite import proxqp

from multiarm_sca.runtime.qp import ControlQP

_STATUS_NAMES = {
    getattr(proxqp, name): name
    for name in dir(proxqp)
    if name.startswith("PROXQP_") and isinstance(getattr(proxqp, name), proxqp.QPSolverOutput)
}


_EMPTY = np.zeros(0)


def is_diagonal(H: np.ndarray) -> bool:
    """H (n, n) has no nonzero entry off its diagonal."""
    return not np.count_nonzero(H - np.diag(np.diag(H)))


_SOLVED = proxqp.PROXQP_SOLVED


@dataclass(slots=True)
class SolveResult:
    """Outcome of one solve.

    Attributes:
        found: the solution is accepted (solved and verified).
        x: primal solution (a copy; meaningful only if ``found``).
        y: equality multipliers; z: inequality multipliers followed by box multipliers
            (proxsuite convention: ``Hx + g + Aᵀy + Cᵀz[:n_in] + z[n_in:] = 0``); empty
            unless the solver keeps duals.
        status: proxsuite status name, or the reason the solution was refused.
        iterations: solver iterations.
        violation: primal residual of x reported by proxsuite (inf if x is not finite).
    """

    found: bool
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    status: str
    iterations: int
    violation: float


def acceptance(solved: bool, name: str, x: np.ndarray, violation: float, tol: float):
    """The acceptance rule of every solve: ``(found, violation, status name)``. A solution is
    used only if the solver says solved, x is finite and the primal residual ``violation``
    is within ``tol`` (x·x overflows only for |x| > 1e154: refused too)."""
    if not math.isfinite(float(x @ x)):
        violation = math.inf
    found = solved and violation <= tol
    if solved and not found:
        name = f"{name} but violation {violation:.2e} > {tol:.0e}"
    return found, violation, name


def retried(warm: bool, first: SolveResult, again: Callable[[], SolveResult]) -> SolveResult:
    """``first``, or when it was warm started and refused, the solve ``again`` from scratch
    (its iterations include the first's): a warm start far from the new solution (after a
    jump in q, or a command at the velocity limits) can exhaust the iterations on a problem a
    cold start solves."""
    if not (warm and not first.found):
        return first
    retry = again()
    retry.iterations += first.iterations
    if not retry.found:
        retry.status = f"{first.status}; from scratch {retry.status}"
    return retry


#: duality-gap tolerance of the solves whose box moves every step (the acceleration and jerk
#: limits): a warm start from the previous solution can pass proxsuite's primal and dual
#: residuals with its old box multipliers on a bound that is no longer active (the previous
#: command at the bottom of a box that moved up by a·dt: 0 iterations, not optimal); the gap
#: catches it. (step.hpp kDualityGap)
DUALITY_GAP = 1e-7


class DenseQPSolver:
    """A proxsuite dense QP of fixed size, initialised on the first solve and updated after.

    Args:
        n, n_eq, n_in: sizes of the QP.
        eps_abs: proxsuite absolute tolerance.
        max_iter: proxsuite iteration limit.
        tol: largest primal residual accepted.
        keep_duals: copy the multipliers into each :class:`SolveResult` (for KKT checks).
        diagonal_hessian: every H this solver sees is diagonal (proxsuite's diagonal Hessian
            type: cheaper products in every iteration); checked at each (re)initialisation.
        duality_gap: check the duality gap too (:data:`DUALITY_GAP`).
        warm_start: start each solve from the previous result (False: from no initial
            guess, for QPs whose objective changes every solve).
    """

    def __init__(
        self,
        n: int,
        n_eq: int,
        n_in: int,
        eps_abs: float = 1e-9,
        max_iter: int = 100,
        tol: float = 1e-6,
        keep_duals: bool = True,
        diagonal_hessian: bool = False,
        duality_gap: bool = False,
        warm_start: bool = True,
    ):
        self.n, self.n_eq, self.n_in = n, n_eq, n_in
        self.warm_start = bool(warm_start)
        self.duality_gap = bool(duality_gap)
        self.tol = tol
        self.keep_duals = keep_duals
        self.diagonal_hessian = bool(diagonal_hessian)
        self.eps_abs, self.max_iter = eps_abs, max_iter
        self._qp = self._new_qp()
        self._ready = False

    def _new_qp(self):
        """A new proxsuite QP object: no previous result, no adapted penalty parameters."""
        hessian = proxqp.dense.HessianType
        qp = proxqp.dense.QP(
            self.n, self.n_eq, self.n_in, True,
            hessian.Diagonal if self.diagonal_hessian else hessian.Dense,
            proxqp.dense.DenseBackend.PrimalDualLDLT,
        )  # fmt: skip
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = 0.0
        # proxsuite's default infeasibility threshold (1e-4) declared feasible QPs with many
        # near-parallel rows (touching geometry pairs of the near field) infeasible
        s.eps_primal_inf = self.eps_abs
        s.max_iter = self.max_iter
        s.verbose = False
        s.initial_guess = (
            proxqp.WARM_START_WITH_PREVIOUS_RESULT if self.warm_start else proxqp.NO_INITIAL_GUESS
        )
        if self.duality_gap:  # see DUALITY_GAP
            s.check_duality_gap = True
            s.eps_duality_gap_abs = DUALITY_GAP
            s.eps_duality_gap_rel = 0.0
        return qp

    def reset(self) -> None:
        """Forget everything of the previous solves: the next solve starts from a new proxsuite
        object. (Re-initialising the same object is not enough: it keeps the previous result
        as its warm start, and after a diverged solve, e.g. a command of 1e300, every later
        solve from it failed.)"""
        self._qp = self._new_qp()
        self._ready = False

    def solve(self, qp: ControlQP, update_hessian: bool = False) -> SolveResult:
        """Solve ``qp`` (same sizes as at construction). The first call, the first after a
        refused solution (on a new proxsuite object), and ``update_hessian`` (re)initialise
        with H and g; other calls update A, b, C, u and the box only, warm started from the
        previous solution. A warm-started solve that is refused is retried once from scratch:
        a warm start far from the new solution (after a jump in q, or a command at the
        velocity limits) can exhaust the iterations on a problem a cold start solves."""
        warm = self._ready and not update_hessian
        res = self._solve_once(qp, update_hessian)  # (a refused one has reset the solver)
        return retried(warm, res, lambda: self._solve_once(qp, False))

    def _solve_once(self, qp: ControlQP, update_hessian: bool) -> SolveResult:
        solver = self._qp
        try:
            if self._ready and not update_hessian:
                solver.update(
                    A=qp.A if self.n_eq else None,
                    b=qp.b if self.n_eq else None,
                    C=qp.C if self.n_in else None,
                    u=qp.u if self.n_in else None,
                    l_box=qp.l_box,
                    u_box=qp.u_box,
                )
            else:
                if self.diagonal_hessian and not is_diagonal(qp.H):
                    raise ValueError("H is not diagonal (the solver was built for a diagonal H)")
                solver.init(
                    qp.H, qp.g,
                    qp.A if self.n_eq else None, qp.b if self.n_eq else None,
                    qp.C if self.n_in else None, qp.l if self.n_in else None,
                    qp.u if self.n_in else None, qp.l_box, qp.u_box,
                )  # fmt: skip
                self._ready = True
            solver.solve()
        except (RuntimeError, ValueError, TypeError) as exc:
            self.reset()
            nan = np.full(self.n, np.nan)
            return SolveResult(False, nan, _EMPTY, _EMPTY, f"error: {exc}", 0, math.inf)
        res = solver.results
        info = res.info
        x = res.x.copy()  # res.x is a view of the solver's memory
        status = info.status
        name = _STATUS_NAMES.get(status) or str(status).rsplit(".", 1)[-1]
        found, violation, name = acceptance(
            status is _SOLVED, name, x, float(info.pri_res), self.tol
        )
        if not found:
            self.reset()  # never warm start from a refused solution
        if self.keep_duals:
            y, z = np.array(res.y), np.array(res.z)
        else:
            y = z = _EMPTY
        return SolveResult(found, x, y, z, name, info.iter, violation)
