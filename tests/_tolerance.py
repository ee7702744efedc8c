"""Floating-point tolerances that follow from the computation, for tests that run on any
IEEE-754 machine, BLAS and instruction set.

A sum or dot product of n terms computed in any order (BLAS blocking, SIMD width, FMA
contraction, a compiler's reassociation) differs from the exact value by at most
γₙ·Σ|terms|, with γₙ = n·u / (1 − n·u) and u the unit roundoff (Higham, *Accuracy and
Stability of Numerical Algorithms*, §3.1). Two correct implementations of the same formula,
each within that bound, differ by at most twice it: that is the tolerance of a comparison
between two evaluations (two machines, two code paths, a committed vector and today's value).

A value that went through an iterative solver is compared at the solver's own accuracy
(its ``eps_abs``), scaled by the conditioning the test states; never below it.
"""

from __future__ import annotations

import numpy as np

EPS64 = float(np.finfo(np.float64).eps)
EPS32 = float(np.finfo(np.float32).eps)


def gamma_n(n: int, dtype=np.float64) -> float:
    """γₙ = n·u / (1 − n·u), u = eps/2 of ``dtype``: the relative rounding bound of an n-term
    sum or dot product."""
    u = float(np.finfo(dtype).eps) / 2.0
    if n * u >= 1.0:
        raise ValueError(f"{n} terms exceed the bound of {np.dtype(dtype).name}")
    return n * u / (1.0 - n * u)


def sum_tolerance(n: int, magnitude, dtype=np.float64) -> float:
    """Largest difference of two evaluations of an n-term sum whose Σ|terms| is ``magnitude``
    (a float or an array: its largest entry), each computed in ``dtype``."""
    mag = float(np.max(np.abs(magnitude))) if np.size(magnitude) else 0.0
    return 2.0 * gamma_n(n, dtype) * mag


def assert_sums_close(actual, desired, n: int, magnitude=None, dtype=np.float64, what="") -> None:
    """``actual`` equals ``desired`` within :func:`sum_tolerance` (n terms; ``magnitude`` is
    Σ|terms|, by default the largest |desired|, at least 1 ulp of scale 1)."""
    actual, desired = np.asarray(actual, dtype=float), np.asarray(desired, dtype=float)
    assert np.shape(actual) == np.shape(desired), f"{what}: shapes {actual.shape} {desired.shape}"
    finite = np.isfinite(desired)
    # infinities (an unbounded side of a box) and NaNs must sit at the same places
    np.testing.assert_array_equal(actual[~finite], desired[~finite], err_msg=what)
    actual, desired = actual[finite], desired[finite]
    if magnitude is None:
        magnitude = np.abs(desired).max(initial=0.0)
    mag = float(np.max(np.abs(magnitude), initial=0.0))
    tol = sum_tolerance(n, mag, dtype)
    diff = float(np.abs(actual - desired).max(initial=0.0))
    assert diff <= tol, f"{what}: differs by {diff:.3g} > {tol:.3g} ({n} terms, |terms| {mag})"


#: largest difference [rad/s] of two control-step velocities that solve the same QP, one by the
#: compiled step's dual active set (exact to rounding) and one by proxsuite, which stops at a
#: KKT residual of eps_abs = 1e-9: with the joint weight 10⁻³ as the Hessian's smallest
#: eigenvalue, its q̇ is within √n·eps_abs/10⁻³ ≈ 4·10⁻⁶ of the exact one (n = 14 joints)
QP_QDOT_TOL = 1e-5
