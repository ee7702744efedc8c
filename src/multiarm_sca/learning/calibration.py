"""Conservative calibration: the bias offset that bounds the missed-collision rate.

With ``Γ = 1 + h − offset``, a collided configuration is missed when ``h > offset``. On a
held-out calibration split with collided decision values ``h_c`` (n_c of them), the smallest
offset ≥ 0 with at most ``⌊target·n_c⌋`` values above it is the (⌊target·n_c⌋+1)-th largest
``h_c`` (or 0 if that is negative). The price is the false-alarm rate at that offset.

How many collided rows a target needs (:func:`rows_needed`): the offset meets the target on
the calibration rows by construction, but that says something about the rate in use only if
the rows could have shown a miss rate above the target. If the true rate were ``target``, n
independent collided rows would show no miss with probability ``(1 − target)^n ≈
exp(−n·target)``; for that to be at most 1 − c (c = :data:`CONFIDENCE`, 95 %), so that a
calibration with no miss shows the rate is at most the target with confidence c,
``n ≥ ln(1 − c) / ln(1 − target) ≈ 3.0 / target`` (the "rule of three"): 2995 collided rows
for the default target 0.001. With fewer, ⌊target·n_c⌋ = 0 and the offset is simply the
largest collided value seen: no rate of ``target`` was measured. :func:`support_message`
says so with the numbers; ``train`` prints it as a warning.
"""

from __future__ import annotations

import math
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
        n_collided: collided rows of the calibration split.
        rows_needed: collided rows the target needs (:func:`rows_needed`; 0 for target 0).
    """

    offset: float
    target: float
    before: dict
    after: dict
    n_collided: int = 0
    rows_needed: int = 0

    @property
    def supported(self) -> bool:
        """Whether the calibration split has the collided rows its target needs."""
        return self.n_collided >= self.rows_needed


#: confidence with which a calibration that misses no collided row shows the missed-collision
#: rate is at most the target (see the module doc)
CONFIDENCE = 0.95


def rows_needed(target: float, confidence: float = CONFIDENCE) -> int:
    """Fewest rows of a class on which a rate of at most ``target`` is shown with
    ``confidence`` when none of them is an event: the smallest n with
    ``(1 − target)^n ≤ 1 − confidence`` (≈ 3.0 / target at 95 %). 0 for target 0 (the offset
    is then the largest collided value, whatever the number of rows: no rate is claimed).

    Raises:
        CalibrationError: target outside [0, 1) or confidence outside (0, 1).
    """
    if not 0.0 <= target < 1.0:
        raise CalibrationError(f"calibration target must be in [0, 1), got {target}")
    if not 0.0 < confidence < 1.0:
        raise CalibrationError(f"confidence must be in (0, 1), got {confidence}")
    if target == 0.0:
        return 0
    n = math.log1p(-confidence) / math.log1p(-target)
    return math.ceil(n - 1e-9)  # an n that is an integer up to rounding counts as reached


def smallest_target(n: int, confidence: float = CONFIDENCE) -> float:
    """The smallest rate ``n`` rows of a class can show (the inverse of :func:`rows_needed`):
    ``1 − (1 − confidence)^(1/n)`` (≈ 3.0 / n at 95 %); 1 for n = 0."""
    return 1.0 if n <= 0 else -math.expm1(math.log1p(-confidence) / n)


def support_message(cal: Calibration, n_rows: int | None = None, fraction: float | None = None):
    """None when the calibration split had the collided rows its target needs, else one
    line saying what the calibration does and does not show, with the numbers: the rows it
    had and needed, the smallest target those rows support and (given the dataset's rows
    ``n_rows`` and the ``fraction`` held out for calibration) the fraction that would hold
    enough collided rows."""
    if cal.supported:
        return None
    n, need = cal.n_collided, cal.rows_needed
    pct = f"{100 * CONFIDENCE:g} %"
    text = (
        f"the calibration split has {n} collided rows, too few to measure a missed-collision "
        f"rate of {cal.target:g}: with no miss among n collided rows the rate is below the "
        f"target with {pct} confidence only if (1 − {cal.target:g})^n ≤ {1 - CONFIDENCE:.2g}, "
        f"i.e. n ≥ {need} (≈ 3/target). The offset {cal.offset:.4g} meets the target on these "
        f"rows only; they support a target of {smallest_target(n):.2g} or more"
    )
    if n_rows and fraction and n:
        want = fraction * need / n
        if want < 1.0:
            text += f", or hold out --calibration-fraction {math.ceil(want * 100) / 100:g}"
        else:
            text += f"; {n_rows} rows are too few at any --calibration-fraction"
    return text + "."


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
        n_collided=int(hc.size),
        rows_needed=rows_needed(target),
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
