"""The quadratic programs of one control step, built separately from their solution.

Control QP, decision variables ``z = (q̇, s)`` with q̇ ∈ Rⁿ [rad/s] and the task slack
s ∈ Rᵐ (m = 3 per arm, or 6 with twists)::

    min_z  ½ q̇ᵀ W q̇ + ½ ρ ‖s‖²
    s.t.   J(q) q̇ − s = ẋ_des                          (task-frame velocities, world frame)
           −∇Γᵢ(q)ᵀ q̇ ≤ bᵢ(Γᵢ)          i = 1..p      (one per model, see ``barrier``)
           q̇_min(q) ≤ q̇ ≤ q̇_max(q)                   (see ``limits``; s unbounded)

in the proxsuite form ``min ½zᵀHz + gᵀz, Az = b, l ≤ Cz ≤ u, l_box ≤ z ≤ u_box``. Each
collision row is divided by ‖∇Γᵢ‖ (``C = −∇Γᵢᵀ/‖∇Γᵢ‖``, ``u = bᵢ/‖∇Γᵢ‖``): the same feasible set,
well conditioned even where ∇Γ is tiny. A zero gradient gives a zero row with ``u = bᵢ ≥ 0``.

Fallback QP (used when the control QP is infeasible or fails), variables ``(q̇, t)``, t ∈ Rᵖ::

    min  ½ q̇ᵀ W q̇ + ½ σ ‖t‖²    s.t.  −∇Γᵢᵀ q̇ − tᵢ ≤ bᵢ,  t ≥ 0,  q̇_min ≤ q̇ ≤ q̇_max

always feasible (q̇ = 0, t = max(0, −b)): the velocity that violates the collision constraints
least (in the σ-weighted least-squares sense), with no task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from multiarm_sca.runtime.barrier import BarrierSettings


@dataclass
class ControlQP:
    """Matrices of a QP in proxsuite's dense form (with box constraints).

    Attributes:
        H, g: objective ½zᵀHz + gᵀz.
        A, b: equalities Az = b.
        C, l, u: inequalities l ≤ Cz ≤ u (l = −inf).
        l_box, u_box: bounds of z.
        n_qdot: the first ``n_qdot`` entries of z are q̇; the rest are slacks.
        finite: every Γᵢ and ∇Γᵢ the collision rows were built from was finite (set by
            :func:`build_qp` / :func:`build_fallback_qp`); if not, no solution may be used.
    """

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    l_box: np.ndarray
    u_box: np.ndarray
    n_qdot: int
    finite: bool = True

    @property
    def n(self) -> int:
        return int(self.H.shape[0])

    @property
    def n_eq(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_in(self) -> int:
        return int(self.C.shape[0])

    @classmethod
    def allocate(cls, n_qdot: int, n_slack: int, n_eq: int, n_in: int) -> ControlQP:
        n = n_qdot + n_slack
        return cls(
            H=np.zeros((n, n)),
            g=np.zeros(n),
            A=np.zeros((n_eq, n)),
            b=np.zeros(n_eq),
            C=np.zeros((n_in, n)),
            l=np.full(n_in, -np.inf),
            u=np.zeros(n_in),
            l_box=np.full(n, -np.inf),
            u_box=np.full(n, np.inf),
            n_qdot=n_qdot,
        )

    def violation(self, z: np.ndarray) -> float:
        """Largest violation of any constraint at z (0 when all hold)."""
        worst = 0.0
        if self.n_eq:
            worst = max(worst, float(np.max(np.abs(self.A @ z - self.b))))
        if self.n_in:
            Cz = self.C @ z
            worst = max(worst, float(np.max(np.maximum(Cz - self.u, self.l - Cz))))
        worst = max(worst, float(np.max(np.maximum(z - self.u_box, self.l_box - z))))
        return worst


def _weight_matrix(weights: np.ndarray | float, n: int) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    if w.ndim == 0:
        return float(w) * np.eye(n)
    if w.shape == (n,):
        return np.diag(w)
    if w.shape == (n, n):
        return w
    raise ValueError(f"weights must be a scalar, ({n},) or ({n}, {n}); got shape {w.shape}")


def build_qp(
    task_jacobian: np.ndarray,
    xdot_des: np.ndarray,
    gammas: np.ndarray,
    gamma_grads: np.ndarray,
    qdot_lower: np.ndarray,
    qdot_upper: np.ndarray,
    weights: np.ndarray | float = 1e-3,
    rho: float = 1.0,
    barrier: BarrierSettings | None = None,
    out: ControlQP | None = None,
) -> ControlQP:
    """Build (or, with ``out``, refill in place) the control QP of the module docstring.

    Args:
        task_jacobian: (m, n) stacked task Jacobians J(q) (rows of arm 0, then arm 1, …).
        xdot_des: (m,) desired task velocities [m/s] (and [rad/s] for twists), world frame.
        gammas: (p,) Γᵢ(q) of the models.
        gamma_grads: (p, n) ∇Γᵢ(q).
        qdot_lower, qdot_upper: (n,) velocity box [rad/s], lower ≤ 0 ≤ upper.
        weights: W, scalar, (n,) diagonal or (n, n) symmetric positive definite.
        rho: slack weight ρ > 0.
        barrier: collision-constraint settings (default :class:`BarrierSettings`).
        out: a QP of the same sizes to refill; H is only written when ``out`` is None.

    Returns:
        The :class:`ControlQP`.
    """
    m, n = task_jacobian.shape
    p = len(gammas)
    barrier = barrier or BarrierSettings()
    if out is None:
        out = ControlQP.allocate(n, m, m, p)
        out.H[:n, :n] = _weight_matrix(weights, n)
        out.H[n:, n:] = rho * np.eye(m)
        out.A[:, n:] = -np.eye(m)
    if task_jacobian.base is not out.A:  # the controller fills a view of A itself
        out.A[:, :n] = task_jacobian
    out.b[:] = xdot_des
    if p:
        fill_collision_rows(gammas, gamma_grads, qdot_lower, qdot_upper, barrier, out)
    _set_box(out, qdot_lower, qdot_upper)
    return out


def _set_box(out: ControlQP, lo: np.ndarray, hi: np.ndarray) -> None:
    out.l_box[: out.n_qdot] = lo
    out.u_box[: out.n_qdot] = hi


def fill_collision_rows(
    gammas: np.ndarray,
    grads: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    barrier: BarrierSettings,
    out: ControlQP,
    accel: np.ndarray | None = None,
    outer: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Rows ``−∇Γᵢᵀ/‖∇Γᵢ‖`` and bounds ``bᵢ/‖∇Γᵢ‖`` (same feasible set as ``−∇Γᵢᵀq̇ ≤ bᵢ``,
    b from :meth:`BarrierSettings.bound`, with the acceleration limits ``accel`` if given;
    better conditioned); a zero gradient
    gives a zero row with bound ``bᵢ ≥ 0``. Sets ``out.finite`` (Γᵢ and ‖∇Γᵢ‖ finite for
    every i)."""
    n = len(lo)
    finite = True
    for i in range(len(gammas)):
        g, row = grads[i], out.C[i, :n]
        gamma = float(gammas[i])
        b = barrier.bound(gamma, g, lo, hi, accel, outer)
        norm = math.sqrt(float(g @ g))
        if norm > 0.0:
            np.multiply(g, -1.0 / norm, out=row)
            b /= norm
        else:
            row[:] = 0.0
        out.u[i] = b
        finite = finite and math.isfinite(gamma) and math.isfinite(norm)
    out.finite = finite


def fill_clearance_rows(
    distance: np.ndarray,
    grads: np.ndarray,
    margin: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    barrier: BarrierSettings,
    out: ControlQP,
    rows: slice,
    accel: np.ndarray | None = None,
    outer: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Clearance rows ``−∇dᵢᵀ/‖∇dᵢ‖ q̇ ≤ bᵢ/‖∇dᵢ‖`` (b from
        :meth:`BarrierSettings.clearance_bounds`, with ``accel`` if given) into the rows
        ``rows`` of ``out``, the first
        ``len(distance)`` of them; the rest of the slice, and rows with d = +inf (a source with
    nothing near), become inactive (zero row, bound 1). A zero
        gradient gives a zero row with bound ``max(b, 0)``. ANDs ``out.finite`` with the finiteness
        of d and ∇d (call after :func:`fill_collision_rows`)."""
    n = len(lo)
    count = len(distance)
    start = rows.start or 0
    C = out.C[start : start + count, :n]
    u = out.u[start : start + count]
    if count:
        distance = np.asarray(distance, dtype=float)
        far = np.isposinf(distance)  # a source with nothing near: no row
        any_far = bool(far.any())
        d = np.where(far, 1.0, distance) if any_far else distance
        b = barrier.clearance_bounds(d, margin, grads, lo, hi, accel, outer)
        norm = np.sqrt(np.einsum("ij,ij->i", grads, grads))
        if not any_far and bool(norm.min() > 0.0):  # the common case
            np.divide(grads, -norm[:, None], out=C)
            np.divide(b, norm, out=u)
        else:
            ok = norm > 0.0
            safe = np.where(ok, norm, 1.0)
            np.divide(grads, -safe[:, None], out=C)
            C[~ok | far] = 0.0
            u[:] = np.where(far, 1.0, np.where(ok, b / safe, np.maximum(b, 0.0)))
        out.finite = out.finite and math.isfinite(float(u.sum()) + float(C.sum()))
    out.C[start + count : rows.stop, :n] = 0.0
    out.u[start + count : rows.stop] = 1.0


def build_fallback_qp(
    gammas: np.ndarray,
    gamma_grads: np.ndarray,
    qdot_lower: np.ndarray,
    qdot_upper: np.ndarray,
    weights: np.ndarray | float = 1e-3,
    sigma: float = 1e6,
    barrier: BarrierSettings | None = None,
    out: ControlQP | None = None,
) -> ControlQP:
    """Build (or refill) the fallback QP of the module docstring (no equality constraints).

    Args:
        gammas, gamma_grads, qdot_lower, qdot_upper, weights, barrier: as in :func:`build_qp`.
        sigma: weight σ of the constraint violations t.
        out: a QP of the same sizes to refill.
    """
    p, n = np.shape(gamma_grads)
    barrier = barrier or BarrierSettings()
    if out is None:
        out = ControlQP.allocate(n, p, 0, p)
        out.H[:n, :n] = _weight_matrix(weights, n)
        out.H[n:, n:] = sigma * np.eye(p)
        out.C[:, n:] = -np.eye(p)
        out.l_box[n:] = 0.0
    fill_collision_rows(gammas, gamma_grads, qdot_lower, qdot_upper, barrier, out)
    _set_box(out, qdot_lower, qdot_upper)
    return out
