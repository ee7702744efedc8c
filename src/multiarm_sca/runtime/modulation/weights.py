"""Weights that blend the modulations of several obstacles.

Product combination (Khansari & Billard 2012), with ``gᵏ = Γᵏ − 1`` (clipped at a tiny
positive value so that a point on or inside an obstacle gets that obstacle's full weight):

    wⁱ = Π_{k≠i} gᵏ / (gᵏ + gⁱ)            ∈ (0, 1],   wⁱ → 1 on the surface of i, wᵏ → 0 there.

Directional sum (Huber, Billard & Slotine 2019): normalised inverse distances

    wⁱ = (1/gⁱ) / Σₖ (1/gᵏ)                 Σ wⁱ = 1.
"""

from __future__ import annotations

import numpy as np

#: floor of Γ − 1 in the weights
_G_FLOOR = 1e-12


def product_weights(gammas: np.ndarray) -> np.ndarray:
    """``wⁱ = Π_{k≠i} gᵏ/(gᵏ + gⁱ)`` for Γ (N, K) -> (N, K). With K = 1 the weight is 1."""
    G = np.maximum(np.asarray(gammas, dtype=float) - 1.0, _G_FLOOR)
    n, k = G.shape
    if k == 1:
        return np.ones((n, 1))
    ratio = G[:, None, :] / (G[:, None, :] + G[:, :, None])  # [n, i, k] = g_k / (g_k + g_i)
    idx = np.arange(k)
    ratio[:, idx, idx] = 1.0
    return ratio.prod(axis=2)


def inverse_distance_weights(gammas: np.ndarray) -> np.ndarray:
    """``wⁱ ∝ 1/(Γⁱ − 1)``, normalised to sum 1 over the obstacles: Γ (N, K) -> (N, K)."""
    G = np.maximum(np.asarray(gammas, dtype=float) - 1.0, _G_FLOOR)
    m = G.min(axis=1, keepdims=True)
    inv = m / G  # scaled by the min to stay finite
    return inv / inv.sum(axis=1, keepdims=True)
