"""Solve a :class:`~multiarm_sca.runtime.qp.ControlQP` with proxsuite's dense ProxQP, built once
and updated in place each step (warm start from the previous solution, native box constraints).

A solution is accepted only if proxsuite reports ``PROXQP_SOLVED``, x is finite and the
primal residual (every constraint, box included, infinity norm) is at most ``tol``; anything
else is returned with ``found = False`` (the caller decides the fallback). Never trust ``x``
without ``found``. (The controller re-checks the collision rows on the velocity it returns.)
"""

from __future__ import annotations

import math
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


@dataclass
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


class DenseQPSolver:
    """A proxsuite dense QP of fixed size, initialised on the first solve and updated after.

    Args:
        n, n_eq, n_in: sizes of the QP.
        eps_abs: proxsuite absolute tolerance.
        max_iter: proxsuite iteration limit.
        tol: largest primal residual accepted.
        keep_duals: copy the multipliers into each :class:`SolveResult` (for KKT checks).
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
    ):
        self.n, self.n_eq, self.n_in = n, n_eq, n_in
        self.tol = tol
        self.keep_duals = keep_duals
        self._qp = proxqp.dense.QP(
            n, n_eq, n_in, True, proxqp.dense.HessianType.Dense,
            proxqp.dense.DenseBackend.PrimalDualLDLT,
        )  # fmt: skip
        s = self._qp.settings
        s.eps_abs = eps_abs
        s.eps_rel = 0.0
        s.max_iter = max_iter
        s.verbose = False
        s.initial_guess = proxqp.WARM_START_WITH_PREVIOUS_RESULT
        self._ready = False

    def reset(self) -> None:
        """Forget the previous solution: the next solve initialises from scratch."""
        self._ready = False

    def solve(self, qp: ControlQP, update_hessian: bool = False) -> SolveResult:
        """Solve ``qp`` (same sizes as at construction). The first call, the first after a
        refused solution, and ``update_hessian`` (re)initialise with H and g; other calls
        update A, b, C, u and the box only."""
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
                solver.init(
                    qp.H, qp.g,
                    qp.A if self.n_eq else None, qp.b if self.n_eq else None,
                    qp.C if self.n_in else None, qp.l if self.n_in else None,
                    qp.u if self.n_in else None, qp.l_box, qp.u_box,
                )  # fmt: skip
                self._ready = True
            solver.solve()
        except (RuntimeError, ValueError, TypeError) as exc:
            self._ready = False
            nan = np.full(self.n, np.nan)
            return SolveResult(False, nan, np.zeros(0), np.zeros(0), f"error: {exc}", 0, math.inf)
        res = solver.results
        info = res.info
        x = np.array(res.x)
        status = info.status
        name = _STATUS_NAMES.get(status) or str(status).rsplit(".", 1)[-1]
        found = status == proxqp.PROXQP_SOLVED
        violation = float(info.pri_res) if math.isfinite(float(x.sum())) else math.inf
        if found and not violation <= self.tol:
            found = False
            name = f"{name} but violation {violation:.2e} > {self.tol:.0e}"
        if not found:
            self._ready = False  # do not warm start from a refused solution
        if self.keep_duals:
            y, z = np.array(res.y), np.array(res.z)
        else:
            y = z = _EMPTY
        return SolveResult(found, x, y, z, name, int(info.iter), violation)
