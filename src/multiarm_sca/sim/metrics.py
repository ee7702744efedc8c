"""Metrics over many episodes, and the comparison table (with / without the SCA constraint).

Per group of episodes (one scenario, one controller setting):

* ``collision_rate``: fraction of episodes with at least one step in ground-truth contact.
* ``goal_reached_rate``: fraction of episodes where every arm ends within
  :data:`~multiarm_sca.sim.episode.GOAL_TOLERANCE` (2 cm) of its final target; ``arm_reached``
  the same per arm.
* ``final_distance``: mean over arms and episodes of the final distance to target [m].
* ``stalls``: episodes ending with an arm farther than 5 cm from its target while the mean
  joint speed over the last 0.5 s is below 0.05 rad/s (a spurious equilibrium).
* ``min_clearance``: smallest recorded exact clearance [m] over the group (and the median of
  the per-episode minima).
* ``median_final_clearance``: median over the episodes of the exact clearance at the last
  step [m] (close work: how near the goal pose let the hands come).
* ``min_obstacle_distance``: smallest distance [m] of a hand point to the true surface of an
  external obstacle (``obstacle`` scenario; < 0 means the hand entered it).
* ``latency``: median and p99 of the wall time of ``ctrl.step`` over all steps [µs].
* in MuJoCo (:mod:`.physics`): ``mujoco_collisions`` episodes with an arm–arm MuJoCo contact
  (``collisions`` stays the exact coal check), ``max_tracking_error`` the largest servo
  tracking error [rad], ``sim_peak_acceleration`` the largest simulated |q̈| [rad/s²].
* what a real arm executes (:func:`motion_metrics`, commands counted from rest, the first
  included): ``peak_acceleration`` and ``peak_jerk`` (median and max over the episodes of the
  largest ``|Δq̇|/dt`` [rad/s²] and ``|Δq̈|/dt`` [rad/s³] of any joint), ``acc_sign_changes``
  (median and worst episode of the acceleration sign changes per joint per second), and
  ``within_limits``: the share of all steps whose command is within every joint's velocity,
  acceleration and jerk limits (the scene's).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np


def aggregate(summaries: Sequence[dict]) -> dict:
    """Metrics of a group of episode summaries (see module docstring)."""
    n = len(summaries)
    if n == 0:
        return {"episodes": 0}
    lat = np.concatenate([np.asarray(s["latency"]) for s in summaries]) * 1e6
    arms = np.asarray([s["reached_arms"] for s in summaries], dtype=float)
    clear = np.asarray([s["min_clearance"] for s in summaries], dtype=float)
    final = [s.get("final_clearance", np.nan) for s in summaries]
    status: dict[str, int] = {}
    for s in summaries:
        for k, v in s["status_counts"].items():
            status[k] = status.get(k, 0) + v
    collided = [s for s in summaries if s["collided"]]
    physics: dict = {}
    if any("mujoco_collided" in s for s in summaries):
        physics = {
            "mujoco_collisions": sum(bool(s.get("mujoco_collided")) for s in summaries),
            "mujoco_contact_steps": sum(int(s.get("mujoco_contact_steps", 0)) for s in summaries),
            "max_tracking_error": _nanmax([s.get("max_tracking_error") for s in summaries]),
            "sim_peak_acceleration": _nanmax([s.get("sim_peak_acceleration") for s in summaries]),
        }
    return {
        "episodes": n,
        "collisions": len(collided),
        "collision_rate": len(collided) / n,
        "collided_seeds": [s["seed"] for s in collided],
        "goal_reached": sum(s["reached"] for s in summaries),
        "goal_reached_rate": float(np.mean([s["reached"] for s in summaries])),
        "arm_reached_rate": float(arms.mean()),
        "final_distance": float(np.mean([np.mean(s["final_distance"]) for s in summaries])),
        "stalls": sum(s["stalled"] for s in summaries),
        "min_clearance": _nanmin(clear),
        "median_min_clearance": _nanmedian(clear),
        "median_final_clearance": _nanmedian(final),
        "min_obstacle_distance": _nanmin([s["min_obstacle_distance"] for s in summaries]),
        "latency_median_us": float(np.median(lat)),
        "latency_p99_us": float(np.percentile(lat, 99)),
        "steps": int(lat.size),
        "status": status,
        **physics,
        **_motion_aggregate(summaries),
    }


#: accelerations below this fraction of a joint's limit have no sign (solver noise about 0)
SIGN_DEADBAND = 1e-3


def motion_metrics(
    qdot: np.ndarray,
    dt: float,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    jerk: np.ndarray,
) -> dict:
    """Per-episode motion metrics of the commands ``qdot`` (K, n) [rad/s] sent every ``dt``
    [s] from rest: ``peak_acceleration`` [rad/s²], ``peak_jerk`` [rad/s³],
    ``acc_sign_changes_per_s`` (sign changes of q̈ per joint per second; accelerations below
    :data:`SIGN_DEADBAND` of the limit have no sign), ``steps_within_limits`` (steps whose
    command is within the velocity, acceleration and jerk limits of every joint, to 1e-6
    relative) and ``steps``."""
    v = np.asarray(qdot, dtype=float)
    k, n = v.shape
    if k == 0:
        return {"peak_acceleration": 0.0, "peak_jerk": 0.0, "acc_sign_changes_per_s": 0.0,
                "steps_within_limits": 0, "steps": 0}  # fmt: skip
    acc = np.diff(v, axis=0, prepend=np.zeros((1, n))) / dt
    jrk = np.diff(acc, axis=0, prepend=np.zeros((1, n))) / dt
    sign = np.where(np.abs(acc) > SIGN_DEADBAND * acceleration, np.sign(acc), 0.0)
    changes = 0
    for j in range(n):
        s = sign[:, j][sign[:, j] != 0]
        changes += int(np.count_nonzero(s[1:] != s[:-1]))
    ok = (
        np.all(np.abs(v) <= velocity * (1 + 1e-6), axis=1)
        & np.all(np.abs(acc) <= acceleration * (1 + 1e-6), axis=1)
        & np.all(np.abs(jrk) <= jerk * (1 + 1e-6), axis=1)
    )
    return {
        "peak_acceleration": float(np.abs(acc).max()),
        "peak_jerk": float(np.abs(jrk).max()),
        "acc_sign_changes_per_s": changes / (n * k * dt),
        "steps_within_limits": int(ok.sum()),
        "steps": int(k),
    }


def _motion_aggregate(summaries: Sequence[dict]) -> dict:
    rows = [s["motion"] for s in summaries if s.get("motion")]
    if not rows:
        return {}
    out: dict = {}
    for key in ("peak_acceleration", "peak_jerk", "acc_sign_changes_per_s"):
        values = [r[key] for r in rows]
        out[f"{key}_median"] = float(np.median(values))
        out[f"{key}_max"] = float(np.max(values))
    out["within_limits"] = sum(r["steps_within_limits"] for r in rows) / max(
        1, sum(r["steps"] for r in rows)
    )
    return out


def close_work_success(summaries: Sequence[dict]) -> tuple[int, int] | None:
    """Close-work success: ``(reached with SCA, reached without)`` over the seeds that the run
    without the constraint reaches (its reference), or None if the summaries do not hold
    close-work episodes in both modes."""
    pose = [s for s in summaries if s["scenario"] == "close-work"]
    ref = {s["seed"] for s in pose if not s["sca"] and s["reached"]}
    with_sca = {s["seed"]: s["reached"] for s in pose if s["sca"]}
    if not pose or not with_sca or all(s["sca"] for s in pose):
        return None
    return sum(bool(with_sca.get(seed)) for seed in ref), len(ref)


def _nanmin(values) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.nanmin(v)) if np.isfinite(v).any() else float("nan")


def _nanmax(values) -> float:
    v = np.asarray([np.nan if x is None else x for x in values], dtype=float)
    return float(np.nanmax(v)) if np.isfinite(v).any() else float("nan")


def _nanmedian(values) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.nanmedian(v)) if np.isfinite(v).any() else float("nan")


def group(summaries: Iterable[dict]) -> dict[tuple[str, bool], list[dict]]:
    """Summaries grouped by (scenario, sca), in first-seen order."""
    out: dict[tuple[str, bool], list[dict]] = {}
    for s in summaries:
        out.setdefault((s["scenario"], bool(s["sca"])), []).append(s)
    return out


def metrics_table(summaries: Sequence[dict], total: bool = True) -> list[dict]:
    """One metrics row per (scenario, sca), plus an ``all`` row per setting when several
    scenarios are present."""
    groups = group(summaries)
    rows = [{"scenario": sc, "sca": sca, **aggregate(g)} for (sc, sca), g in groups.items()]
    scenarios = {sc for sc, _ in groups}
    if total and len(scenarios) > 1:
        for sca in sorted({sca for _, sca in groups}, reverse=True):
            every = [s for s in summaries if bool(s["sca"]) == sca]
            rows.append({"scenario": "all", "sca": sca, **aggregate(every)})
    return rows


COLUMNS = (
    ("scenario", "scenario", "{}"),
    ("sca", "SCA", "{}"),
    ("episodes", "episodes", "{}"),
    ("collisions", "collided", "{}"),
    ("collision_rate", "coll. rate", "{:.3f}"),
    ("mujoco_collisions", "MuJoCo coll.", "{}"),
    ("goal_reached_rate", "reached", "{:.3f}"),
    ("arm_reached_rate", "arm reached", "{:.3f}"),
    ("final_distance", "final dist [m]", "{:.3f}"),
    ("stalls", "stalls", "{}"),
    ("min_clearance", "min clear. [mm]", "{:.1f}"),
    ("median_final_clearance", "final clear. [mm]", "{:.1f}"),
    ("min_obstacle_distance", "hand-obst. [mm]", "{:.1f}"),
    ("latency_median_us", "step p50 [µs]", "{:.0f}"),
    ("latency_p99_us", "step p99 [µs]", "{:.0f}"),
    ("peak_acceleration_median", "q̈ p50 [rad/s²]", "{:.1f}"),
    ("peak_acceleration_max", "q̈ max", "{:.1f}"),
    ("peak_jerk_max", "jerk max [rad/s³]", "{:.0f}"),
    ("acc_sign_changes_per_s_median", "q̈ flips/s p50", "{:.2f}"),
    ("acc_sign_changes_per_s_max", "q̈ flips/s max", "{:.2f}"),
    ("within_limits", "in limits", "{:.4f}"),
)


def format_table(rows: Sequence[dict], markdown: bool = False) -> str:
    """Text (or markdown) table of :func:`metrics_table` rows (the MuJoCo column only when
    the rows have it)."""
    columns = [c for c in COLUMNS if c[0] != "mujoco_collisions" or any(c[0] in r for r in rows)]
    head = [h for _, h, _ in columns]
    body = []
    for r in rows:
        cells = []
        for key, _, fmt in columns:
            v = r.get(key, "")
            if key == "sca":
                v = "on" if v else "off"
            elif key in ("min_clearance", "median_final_clearance", "min_obstacle_distance"):
                v = 1e3 * v
            if isinstance(v, float) and not np.isfinite(v):
                cells.append("-")
            else:
                cells.append(fmt.format(v) if v != "" else "")
        body.append(cells)
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c) + " |" for c in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(c[i]) for c in body)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True)) for cells in body]
    return "\n".join(lines)
