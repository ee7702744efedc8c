"""The self-collision constraint of one arm pair: ``−∇Γᵀ q̇ ≤ k·log(Γ − 1)``, clamped.

Invariant (continuous time). Write ``u = Γ − 1``. The constraint is ``Γ̇ = ∇Γᵀq̇ ≥ −k·log u``:

* where ``Γ ≥ 2`` (u ≥ 1) Γ may decrease, at most at rate ``k·log(Γ − 1)``, which goes to 0 at
  ``Γ = 2``; where ``1 < Γ < 2`` the right-hand side is positive, so Γ must increase.
* Hence, if the constraint holds at every instant, ``Γ(t) ≥ min(Γ(0), 2)`` for all t ≥ 0: the
  level kept is **Γ = 2** (``h − offset = 1``, the SVM margin), and below it Γ never decreases.
  (``u̇ ≥ −k log u`` is Lipschitz at u = 1, so solutions cannot cross u = 1 from above.)

Clamping (the "push-out"). ``log u → −∞`` as Γ → 1, and Γ ≤ 1 (inside the learned collision
region) has no logarithm. With ``δ = delta``, the bound ``r(Γ)`` is ``k·log(Γ − 1)`` for
``Γ − 1 ≥ δ`` and its tangent continuation ``k·(log δ + (Γ − 1 − δ)/δ)`` below (C¹, finite for
every Γ, more negative the deeper the collision). The required rate is further capped by what
the velocity box can deliver, ``Γ̇_max = max_{l ≤ q̇ ≤ u} ∇Γᵀq̇ = Σⱼ max(∇Γⱼ lⱼ, ∇Γⱼ uⱼ) ≥ 0``,
so that each constraint alone is feasible::

    −∇Γᵀ q̇ ≤ b(Γ) = max(r(Γ), −η·Γ̇_max)          (η = push_fraction ∈ (0, 1])

The cap only acts where ``r(Γ) < 0`` (Γ < 2), and ``−η·Γ̇_max ≤ 0``, so Γ̇ ≥ 0 is still required
below the level: the invariant above is unchanged. At Γ ≤ 1 the controller pushes out with
``Γ̇ ≥ min(−r(Γ), η·Γ̇_max) > 0`` (if ∇Γ ≠ 0 and the box allows motion along it).

Discretisation. With ``q⁺ = q + dt·q̇`` and Γ linearised, the map ``u ↦ u − dt·k·log u`` is
increasing for u > dt·k and fixes u = 1, so for ``dt·k < 1`` (checked by the controller)
``Γ_{t+1} ≥ min(Γ_t, 2)`` to first order, without overshoot. The second-order remainder
``½dt²·q̇ᵀ∇²Γ q̇`` is not covered: near the level it can accumulate to a deficit of about
``ε ≈ dt·‖q̇‖²·L/(2k)`` (L a bound on ‖∇²Γ‖ along the path), i.e. in discrete time
``Γ_t ≥ min(Γ_0, 2) − ε`` (plus the QP tolerance), with ε = O(dt).

With acceleration limits (``accel`` given: the controller's limits on, :mod:`.limits`). The
command may change by at most ``aⱼ·dt`` per joint and step, so the rate ``ḣ = ∇hᵀq̇`` of a
barrier function h (Γ or a clearance d) can be raised by at most ``a_h·dt`` per step, with
``a_h = Σⱼ |∇hⱼ|·aⱼ`` (the deceleration along ∇h that the joint limits guarantee, as long as
the joints are not at their velocity limits). A bound that is steeper than the arm can brake
cannot be obeyed, so the rate allowed above the level is also bounded by the speed from which
``β·a_h`` (β = ``brake`` ∈ (0, 1], the share of a_h the barrier counts on) brakes to rest on
the way to the level::

    ḣ ≥ −min(k·(h − h*), √(2·β·a_h·(h − h*)))           (h − h* ≥ 0: d − m, or Γ − 2)

(for Γ the log bound r(Γ) takes the place of k·(h − h*)). Following the square root needs the
deceleration β·a_h ≤ a_h; following k·(h − h*) needs k²·(h − h*), below 2β·a_h where it is the
smaller term; the remaining (1 − β)·a_h is room for the other rows, the change of ∇h and the
discretisation. The cap generalises to a box that need not contain 0 (a moving arm may not
stop in one step): with ``ḣ_max = max_box ∇hᵀq̇`` and ``ḣ_B`` that of the velocity and
position box B (before the acceleration bounds), the bound is ``max(b, −c)`` with
``c = min(η·max(ḣ_B, 0), ḣ_max)``: push out (or brake) as hard as the limited box allows, up to
η of what the velocity box allows, so a row alone is always feasible in its box and a push-out
speeds up at the acceleration limits instead of settling at one period's increment. For a
clearance row the allowed approach is never faster than ``v_safe = √(2·a_d·(d − m_f))``, the
speed from which full deceleration a_d stops at the floor ``m_f = SAFETY_FLOOR·m`` (ḣ_max is
replaced by ``max(ḣ_max, −v_safe)``): when a pair approaches faster than that (its row
appeared too late for the acceleration limits: an approach beyond the activation's braking
speed), the row asks more than the limited box can give and the step relaxes the limits
(jerk, then acceleration; ``limits_relaxed`` says so): safety first. Without ``accel`` the
bound is exactly the one above (the box then contains 0, ḣ_max ≥ 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the floor of a clearance row with the acceleration limits, a fraction of its margin: an
#: approach faster than full deceleration (Σⱼ |∇dⱼ| aⱼ) can stop at ``SAFETY_FLOOR · m`` is
#: not allowed even if the limited box cannot brake it (the step then relaxes the limits)
SAFETY_FLOOR = 0.5


@dataclass(frozen=True)
class BarrierSettings:
    """Parameters of the collision constraint.

    Attributes:
        k: barrier gain [1/s]; the controller requires ``k·dt < 1``.
        delta: below ``Γ − 1 = delta`` the log is continued by its tangent (> 0).
        push_fraction: η, the largest fraction of the velocity box's best rate ``Γ̇_max`` the
            constraint may demand (0 < η ≤ 1).
        brake: β ∈ (0, 1], the share of the deceleration ``a_h = Σⱼ |∇hⱼ| aⱼ`` that the joint
            acceleration limits guarantee which the braking bound counts on (used only when
            acceleration limits are given).
    """

    k: float = 10.0
    delta: float = 0.05
    push_fraction: float = 0.5
    brake: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.k) and self.k > 0):
            raise ValueError(f"barrier gain k must be > 0, got {self.k}")
        if not (math.isfinite(self.delta) and 0 < self.delta < 1):
            raise ValueError(f"delta must be in (0, 1), got {self.delta}")
        if not 0 < self.push_fraction <= 1:
            raise ValueError(f"push_fraction must be in (0, 1], got {self.push_fraction}")
        if not 0 < self.brake <= 1:
            raise ValueError(f"brake must be in (0, 1], got {self.brake}")

    def log_bound(self, gamma: float) -> float:
        """r(Γ): ``k·log(Γ − 1)``, continued by its tangent below ``Γ − 1 = delta`` [1/s]."""
        u = gamma - 1.0
        d = self.delta
        if u >= d:
            return self.k * math.log(u)
        return self.k * (math.log(d) + (u - d) / d)

    def bound(
        self,
        gamma: float,
        grad: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        accel: np.ndarray | None = None,
        outer: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> float:
        """b(Γ) = max(r(Γ), −η·Γ̇_max) of one model [1/s]: the right-hand side of
        ``−∇Γᵀq̇ ≤ b``, for the velocity box ``lo ≤ q̇ ≤ hi`` (lo ≤ 0 ≤ hi). The box's best
        rate Γ̇_max is only computed where r(Γ) < 0 (Γ < 2), the only place it can matter.

        With ``accel`` (n,) the joint acceleration limits [rad/s²]: above the level r(Γ) is
        further bounded by ``√(2β·a_Γ·(Γ − 2))``, ``a_Γ = Σⱼ |∇Γⱼ| aⱼ``, and the cap is the
        general one of the module docstring (the box need not contain 0; ``outer`` the
        velocity box B, default the box itself)."""
        b = self.log_bound(gamma)
        if accel is None:
            if b < 0.0:
                b = max(b, -self.push_fraction * self.best_rate(grad, lo, hi))
            return b
        room = gamma - 2.0
        if room > 0.0:
            b = min(b, math.sqrt(2.0 * self.brake * float(np.abs(grad) @ accel) * room))
        best = self.best_rate(grad, lo, hi)
        outer_best = best if outer is None else self.best_rate(grad, *outer)
        return max(b, -min(self.push_fraction * max(outer_best, 0.0), best))

    @staticmethod
    def best_rate(grad: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        """Γ̇_max = Σⱼ max(∇Γⱼ lⱼ, ∇Γⱼ uⱼ) = Σⱼ ∇Γⱼ·(uⱼ if ∇Γⱼ > 0 else lⱼ) for a box
        l ≤ 0 ≤ u [1/s]."""
        return float(np.where(grad > 0.0, hi, lo) @ grad)

    def clearance_bounds(
        self,
        distance: np.ndarray,
        margin: np.ndarray,
        grads: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        accel: np.ndarray | None = None,
        outer: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Right-hand sides of the clearance rows ``−∇dᵢᵀq̇ ≤ bᵢ`` [m/s]:
        ``bᵢ = max(k·(dᵢ − mᵢ), −η·ḋᵢ_max)``, the cap only where dᵢ < mᵢ.

        Invariant (continuous time): the row is ``ḋ ≥ −k·(d − m)``, so
        ``d(t) − m ≥ (d(0) − m)·e^{−kt}``, i.e. **d(t) ≥ min(d(0), m)**; below the margin d
        never decreases and rises at ``min(k·(m − d), η·ḋ_max) > 0`` (where ∇d ≠ 0 and the box
        allows motion along it). In discrete time (``k·dt < 1``) ``d⁺ − m ≥ (1 − k·dt)(d − m)``
        to first order, the curvature of d adding an O(dt) deficit, as for Γ.

        Args:
            distance: (r,) clearances dᵢ [m].
            margin: (r,) margins mᵢ [m].
            grads: (r, n) ∇dᵢ [m/rad].
            lo, hi: (n,) velocity box [rad/s], lo ≤ 0 ≤ hi (any lo ≤ hi with ``accel``).
            accel: (n,) joint acceleration limits [rad/s²], or None: with them, above the
                margin ``bᵢ = min(k·(dᵢ − mᵢ), √(2β·a_dᵢ·(dᵢ − mᵢ)))``, ``a_dᵢ = Σⱼ |∇dᵢⱼ| aⱼ``,
                and the general cap of the module docstring (``outer``: the velocity box B).
        """
        b = self.k * (np.asarray(distance, dtype=float) - margin)
        if accel is not None:
            a_d = np.abs(grads) @ accel
            room = np.maximum(b, 0.0) / self.k
            b = np.minimum(b, np.sqrt(2.0 * self.brake * a_d * room))
            best = np.einsum("ij,ij->i", np.where(grads > 0.0, hi, lo), grads)
            olo, ohi = (lo, hi) if outer is None else outer
            ob = np.einsum("ij,ij->i", np.where(grads > 0.0, ohi, olo), grads)
            # never slower braking than full deceleration stopping at the floor: past that
            # the row demands more than the limited box gives (safety first: relaxed)
            floor = SAFETY_FLOOR * np.asarray(margin, dtype=float)
            v_safe = np.sqrt(2.0 * a_d * np.maximum(np.asarray(distance, dtype=float) - floor, 0.0))
            best = np.maximum(best, -v_safe)
            return np.maximum(b, -np.minimum(self.push_fraction * np.maximum(ob, 0.0), best))
        below = b < 0.0
        if below.any():
            best = np.einsum("ij,ij->i", np.where(grads > 0.0, hi, lo), grads)
            b = np.where(below, np.maximum(b, -self.push_fraction * best), b)
        return b
