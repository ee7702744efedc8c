"""Classification metrics of a boundary function (the names used throughout, see docs/design.md).

A configuration is called free when ``Γ = 1 + h − offset > 1``, i.e. ``h > offset``; ``Γ = 1``
(the boundary itself) counts as collided, the conservative side.
"""

from __future__ import annotations

import numpy as np

#: the metric names used everywhere (reports, JSON, model metadata)
METRIC_NAMES = ("missed_collision_rate", "false_alarm_rate", "accuracy")


def classification_metrics(y: np.ndarray, h: np.ndarray, offset: float = 0.0) -> dict:
    """Metrics of the decision values h against labels y (+1 free, −1 collided).

    Returns:
        ``missed_collision_rate`` (collided called free / collided), ``false_alarm_rate``
        (free called collided / free), ``accuracy``, and the counts ``n``, ``n_collided``,
        ``n_free``. A rate whose denominator is empty is NaN.
    """
    y = np.asarray(y)
    free_pred = np.asarray(h, dtype=np.float64) - offset > 0.0
    collided = y < 0
    n_col = int(collided.sum())
    n_free = int(y.size - n_col)
    missed = int(np.count_nonzero(free_pred & collided))
    alarms = int(np.count_nonzero(~free_pred & ~collided))
    return {
        "missed_collision_rate": missed / n_col if n_col else float("nan"),
        "false_alarm_rate": alarms / n_free if n_free else float("nan"),
        "accuracy": (y.size - missed - alarms) / y.size if y.size else float("nan"),
        "n": int(y.size),
        "n_collided": n_col,
        "n_free": n_free,
    }


def format_metrics_table(rows: dict[str, dict]) -> str:
    """A text table: one row per named metric set (e.g. test set), in the project's column names."""
    head = f"{'set':<28}{'n':>9}{'collided':>10}{'missed_collision':>18}{'false_alarm':>13}"
    head += f"{'accuracy':>10}"
    lines = [head, "-" * len(head)]
    for name, m in rows.items():
        lines.append(
            f"{name:<28}{m['n']:>9}{m['n_collided']:>10}{m['missed_collision_rate']:>18.5f}"
            f"{m['false_alarm_rate']:>13.5f}{m['accuracy']:>10.5f}"
        )
    return "\n".join(lines)
