"""The one rule for joint vectors: the right shape, finite, and within the position limits.

Every layer validates q with :class:`JointLimits` (``scene.limits``): the scene's batch
functions, the Γ evaluators and the controller. The common case (a finite q of the right shape
inside the limits) is decided with three vectorised operations; anything else gets a
:class:`~multiarm_sca.scene.errors.JointVectorError` that names the offending joint.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from multiarm_sca.scene.errors import JointVectorError

#: tolerance [rad or m] when checking joint vectors against the position limits
LIMIT_TOL = 1e-9
#: how far [rad or m] a *measured* q (an encoder reading) may lie past a position limit and
#: still be clamped onto it by the controller (:meth:`JointLimits.clamp`); further out the
#: controller stops the arms instead (``ControllerSettings.q_tolerance``)
MEASURED_Q_TOLERANCE = 1e-3

_FLOAT64 = np.dtype(np.float64)


def as_real_array(value: Any, what: str, error: type[Exception] = JointVectorError) -> np.ndarray:
    """``value`` as a float64 array of any shape, or ``error(message, value)``.

    The one conversion of numeric inputs (joint vectors, commands): real numbers (floats of
    any width, integers) are converted; what would be converted wrongly or not at all is
    refused with a line naming ``what``: ragged nesting, strings, bytes, ``None``, complex
    numbers (``np.asarray(..., dtype=float)`` would drop the imaginary part), booleans and
    object arrays. Finiteness and shape are the caller's checks.
    """
    if type(value) is np.ndarray:
        if value.dtype is _FLOAT64:  # the common case
            return value
        arr = value
    else:
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError) as exc:  # ragged nesting
            raise error(
                f"{what} is not an array of numbers ({' '.join(str(exc).split())})", value
            ) from None
    kind = arr.dtype.kind
    if kind == "f":
        return arr if arr.dtype == np.float64 else arr.astype(np.float64)
    if kind in "iu":
        return arr.astype(np.float64)
    kinds = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}
    got = kinds.get(kind, f"values of dtype {arr.dtype}")
    raise error(f"{what} must be real numbers, got {got}", value)


class JointLimits:
    """Position limits of the active joints, and the validation of joint vectors.

    Args:
        scene_name: used in error messages.
        names: ``arm/joint`` names, scene order.
        lower, upper: (n,) position limits [rad or m], finite, lower ≤ upper.
        velocity: (n,) velocity limits [rad/s or m/s].
    """

    def __init__(
        self,
        scene_name: str,
        names: Sequence[str],
        lower: np.ndarray,
        upper: np.ndarray,
        velocity: np.ndarray,
    ):
        self.scene_name = scene_name
        self.names = list(names)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.velocity = np.asarray(velocity, dtype=float)
        self.n = len(self.names)
        self._shape = (self.n,)
        self._mid = 0.5 * (self.lower + self.upper)
        self._half = 0.5 * (self.upper - self.lower) + LIMIT_TOL

    def check(self, q, what: str = "q") -> np.ndarray:
        """q as a float array (n,), or :class:`JointVectorError` (thread-safe)."""
        arr = as_real_array(q, what)
        if arr.shape == self._shape:
            if bool(np.all(np.abs(arr - self._mid) <= self._half)):  # NaN compares False
                return arr
        else:
            raise JointVectorError(
                f"{what} has shape {arr.shape}; scene '{self.scene_name}' needs ({self.n},)", q
            )
        self._raise_for_values(arr[None], what)
        return arr  # not reached

    def clamp(self, q, what: str = "q") -> tuple[np.ndarray, float]:
        """A measured q clamped onto the limits, and how far it was past them.

        The rule for a q that comes from sensors: the shape and finiteness are checked as in
        :meth:`check` (:class:`JointVectorError`), values past a limit are not an error here.

        Returns:
            (q clamped into [lower, upper] (a new array), the largest distance [rad or m] of
            a joint past its limit, 0.0 if q is inside).
        """
        arr = as_real_array(q, what)
        if arr.shape != self._shape:
            self.check(arr, what)  # raises for the shape
        if not np.all(np.isfinite(arr)):
            self._raise_for_values(arr[None], what)
        excess = max(float(np.max(self.lower - arr)), float(np.max(arr - self.upper)), 0.0)
        return np.minimum(np.maximum(arr, self.lower), self.upper), excess

    def check_batch(self, Q, what: str = "Q") -> np.ndarray:
        """Q as a float array (N, n), or :class:`JointVectorError` naming the row and joint."""
        arr = as_real_array(Q, what)
        if arr.ndim != 2 or arr.shape[1] != self.n:
            raise JointVectorError(
                f"{what} has shape {arr.shape}; scene '{self.scene_name}' needs (N, {self.n})", Q
            )
        if not bool(np.all(np.abs(arr - self._mid) <= self._half)):
            self._raise_for_values(arr, what)
        return arr

    def _raise_for_values(self, arr: np.ndarray, what: str) -> None:
        bad = ~np.isfinite(arr)

        def row(n: int) -> str:
            return f" (row {n})" if arr.shape[0] > 1 else ""

        if bad.any():
            n, k = np.argwhere(bad)[0]
            raise JointVectorError(
                f"{what} is not finite: {self.names[k]} = {arr[n, k]}" + row(n), arr
            )
        out = (arr < self.lower - LIMIT_TOL) | (arr > self.upper + LIMIT_TOL)
        n, k = np.argwhere(out)[0]
        raise JointVectorError(
            f"{what} outside the joint limits: {self.names[k]} = {arr[n, k]:.6g} not in "
            f"[{self.lower[k]:.6g}, {self.upper[k]:.6g}]" + row(n),
            arr,
        )


class JointOrder:
    """The permutation between the scene's joint order and Pinocchio's.

    Args:
        perm: (n,) ``perm[k]`` is the Pinocchio configuration index of scene joint k.
    """

    def __init__(self, perm: np.ndarray):
        self.perm = np.asarray(perm, dtype=np.intp)
        self.inverse = np.argsort(self.perm)  # q_pin = q[inverse]
        self.identity = bool(np.all(self.perm == np.arange(len(self.perm))))

    def to_pinocchio(self, Q: np.ndarray) -> np.ndarray:
        """Scene-order joint vectors (..., n) in Pinocchio's order (Q itself if the same)."""
        return Q if self.identity else Q[..., self.inverse]
