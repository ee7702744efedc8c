"""Clearance rows for every near body pair of a learned clearance model.

A clearance source of :class:`~multiarm_sca.runtime.controller.SelfCollisionController`
gives one row, ``−∇dᵀq̇ ≤ k·(d − m)``. With d̂ the minimum over body pairs, one row constrains
only the pair that is nearest at that step: when two pairs are about equally near, the
controller can push the other one in, and the nearest pair alternates from step to step while
d̂ falls (measured on panda-pair in adversarial scenarios: contacts). :class:`NearPairs`
gives ``n`` sources instead, the nearest ``n`` pairs within ``window`` of the minimum (as the
near field gives one row per near geometry pair), so that every near pair has its own row:

    rows = NearPairs(model, n=4, window=0.02)
    SelfCollisionController(scene, [], clearance=rows.sources(), margin=0.01)

The pairs are evaluated once per configuration (the sources share a cache keyed by q); a
source without a pair returns the cap and a zero gradient (its row is inactive).
"""

from __future__ import annotations

import numpy as np

from multiarm_sca.runtime.clearance import ClearanceModel


class NearPairs:
    """The ``n`` nearest body pairs of ``model`` within ``window`` [m] of the nearest, as
    ``n`` clearance sources (see the module docstring). Not thread-safe."""

    def __init__(self, model: ClearanceModel, n: int = 4, window: float = 0.02):
        if int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer, got {n}")
        if not (np.isfinite(window) and window >= 0.0):
            raise ValueError(f"window must be a distance >= 0 [m], got {window}")
        self.model, self.n, self.window = model, int(n), float(window)
        self._key: bytes | None = None
        self._rows: list[tuple[float, np.ndarray]] = []

    def rows(self, q: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """``(d̂_k [m], ∇d̂_k)`` of the nearest pairs at q (at most n), nearest first."""
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if key != self._key:
            self._rows = self.model.pair_clearances(q, self.window)[: self.n]
            self._key = key
        return self._rows

    def sources(self) -> list[_PairSource]:
        """n clearance sources: source k gives the k-th nearest pair's row."""
        return [_PairSource(self, k) for k in range(self.n)]


class _PairSource:
    def __init__(self, parent: NearPairs, k: int):
        self.parent, self.k = parent, k

    def clearance_and_grad(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        rows = self.parent.rows(q)
        if self.k < len(rows):
            return rows[self.k]
        return self.parent.model.cap, np.zeros(self.parent.model.scene.n_active)
