"""Conservative calibration: the bias offset that bounds the missed-collision rate.

With ``Γ = 1 + h − offset``, a collided configuration is missed when ``h > offset``. On a
held-out calibration split with collided decision values ``h_c`` (n_c of them), the smallest
offset ≥ 0 with at most ``⌊target·n_c⌋`` values above it is the (⌊target·n_c⌋+1)-th largest
``h_c`` (or 0 if that is negative). The price is the false-alarm rate at that offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiarm_sca.learning.errors import CalibrationError
from multiarm_sca.learning.metrics import classification_metrics


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate_offset`.

    Attributes:
        offset: the offset (≥ 0) to store in the model.
        target: the requested missed-collision rate.
        before, after: metrics on the calibration split at offset 0 and at ``offset``.
    """

    offset: float
    target: float
    before: dict
    after: dict


def calibrate_offset(h: np.ndarray, y: np.ndarray, target: float = 0.001) -> Calibration:
    """Smallest offset ≥ 0 with ``missed_collision_rate ≤ target`` on (h, y).

    Args:
        h: decision values of the calibration split.
        y: its labels, +1 free / −1 collided.
        target: maximum missed-collision rate, in [0, 1).

    Raises:
        CalibrationError: no collided configuration in the split, or a bad target.
    """
    if not 0.0 <= target < 1.0:
        raise CalibrationError(f"calibration target must be in [0, 1), got {target}")
    h = np.asarray(h, dtype=np.float64)
    y = np.asarray(y)
    hc = np.sort(h[y < 0])[::-1]
    if hc.size == 0:
        raise CalibrationError("the calibration split has no collided configuration")
    allowed = int(np.floor(target * hc.size))
    offset = max(0.0, float(hc[allowed])) if allowed < hc.size else 0.0
    return Calibration(
        offset=offset,
        target=float(target),
        before=classification_metrics(y, h, 0.0),
        after=classification_metrics(y, h, offset),
    )


def offset_curve(
    h: np.ndarray, y: np.ndarray, offsets: np.ndarray | None = None, n: int = 200
) -> dict[str, np.ndarray]:
    """Missed-collision and false-alarm rates over a range of offsets (for plots).

    Default offsets: ``n`` points from 0 to the largest collided h (where missed reaches 0).
    """
    h = np.asarray(h, dtype=np.float64)
    y = np.asarray(y)
    if offsets is None:
        top = float(np.max(h[y < 0], initial=0.0))
        offsets = np.linspace(0.0, max(top, 1e-6), n)
    hc = np.sort(h[y < 0])
    hf = np.sort(h[y > 0])
    # missed: h_c > o ; false alarm: h_f <= o
    missed = (hc.size - np.searchsorted(hc, offsets, side="right")) / max(hc.size, 1)
    alarms = np.searchsorted(hf, offsets, side="right") / max(hf.size, 1)
    return {"offset": np.asarray(offsets), "missed": missed, "false_alarm": alarms}
