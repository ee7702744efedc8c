"""One closed-loop episode: DS → controller → integration, with ground truth at every step.

At each control period ``k`` (``t = k·dt``):

1. task positions ``X(q)`` (one forward-kinematics pass, no Jacobian), ``ẋ_des = f(X, t)``
   from the episode's DS;
2. ``q̇ = ctrl.step(q, ẋ_des).qdot`` (a joint-command episode: ``ctrl.filter(q, q̇_des)`` of
   ``episode.joint_command(q)``; the wall time of the call recorded as the step latency);
3. explicit Euler ``q ← clip(q + dt·q̇, lower, upper)`` (:class:`.stepper.ClosedLoopStepper`);
4. ground truth at the new q: exact mesh collision check every step, exact minimum inter-arm
   distance (clearance) every ``clearance_every`` steps and at the last step.

The episode runs to its time limit even after a contact (there is no contact physics: the arms
pass through each other), so collision counts and task success are measured on the same run.
"""

from __future__ import annotations

import logging
import time
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from multiarm_sca.scene import Scene
from multiarm_sca.sim.errors import SimulationError
from multiarm_sca.sim.ground_truth import GroundTruth
from multiarm_sca.sim.metrics import motion_metrics
from multiarm_sca.sim.scenarios import Episode
from multiarm_sca.sim.stepper import ClosedLoopStepper

#: distance to the target [m] under which an arm has reached it
GOAL_TOLERANCE = 0.02
#: an arm is stalled when it ends farther than this from its target [m] ...
STALL_DISTANCE = 0.05
#: ... while the mean joint speed ‖q̇‖ [rad/s] over the last STALL_WINDOW [s] is below this
STALL_SPEED = 0.05
STALL_WINDOW = 0.5
#: default period of the clearance recording [steps]
CLEARANCE_EVERY = 25


@dataclass
class EpisodeRecord:
    """Everything recorded during one episode (arrays indexed by step, times in [s]).

    Attributes:
        scenario, seed, sca: which episode and whether the collision constraint was on.
        t: (K,) time after each step. q: (K + 1, n) joint positions (q[0] the start).
        qdot: (K, n) [rad/s]. hands: (K + 1, n_arms, 3) task positions [m].
        targets: (K + 1, n_arms, 3) target positions [m].
        gamma: (K, n_pairs) Γ of each arm pair at the q the step was computed from (nan
            without models). status: (K,) solver status per step.
        latency: (K,) wall time of ``ctrl.step`` [s]. collided: (K,) ground truth after step.
        clearance_t, clearance: times and (M, n_pairs) exact minimum distance [m].
    """

    scenario: str
    seed: int
    sca: bool
    dt: float
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    hands: np.ndarray
    targets: np.ndarray
    gamma: np.ndarray
    status: np.ndarray
    latency: np.ndarray
    collided: np.ndarray
    clearance_t: np.ndarray
    clearance: np.ndarray
    obstacle_distance: np.ndarray | None = None  # (K + 1,) hand to obstacle surface [m]
    obstacles: tuple = ()  # the episode's SphereSpec obstacles
    ground_truth_time: float = 0.0  # total wall time of the per-step collision checks [s]
    summary: dict = field(default_factory=dict)
    scene_name: str = ""  # the scene the episode ran on (written to its episode file)
    scene_fingerprint: str = ""


@dataclass(frozen=True)
class EpisodeSettings:
    """How an episode is run.

    Attributes:
        dt: control period [s].
        clearance_every: period of the exact clearance recording [steps].
        gain, max_speed: the DS gain A = gain·I [1/s] and speed cap [m/s].
    """

    dt: float = 0.002
    clearance_every: int = CLEARANCE_EVERY
    gain: float = 3.0
    max_speed: float = 0.3


def _status_name(status: object) -> str:
    name = getattr(status, "name", None)
    return str(name if name is not None else status).lower()


def summarize(rec: EpisodeRecord) -> dict:
    """Per-episode metrics: collision, reach and stall per arm, clearance, latency."""
    final = np.linalg.norm(rec.hands[-1] - rec.targets[-1], axis=1)
    window = max(1, round(STALL_WINDOW / rec.dt))
    speed = float(np.linalg.norm(rec.qdot[-window:], axis=1).mean()) if len(rec.qdot) else 0.0
    reached = final < GOAL_TOLERANCE
    far = final > STALL_DISTANCE
    hits = np.flatnonzero(rec.collided)
    statuses, counts = np.unique(rec.status, return_counts=True)
    return {
        "scenario": rec.scenario,
        "seed": rec.seed,
        "sca": rec.sca,
        "collided": bool(hits.size),
        "collision_steps": int(hits.size),
        "first_collision_t": float(rec.t[hits[0]]) if hits.size else float("nan"),
        "final_distance": final.tolist(),
        "reached_arms": reached.tolist(),
        "reached": bool(reached.all()),
        "stalled": bool(far.any() and speed < STALL_SPEED),
        "final_speed": speed,
        "min_clearance": float(np.nanmin(rec.clearance)) if rec.clearance.size else float("nan"),
        "final_clearance": (
            float(np.nanmin(rec.clearance[-1])) if rec.clearance.size else float("nan")
        ),
        "min_gamma": float(np.nanmin(rec.gamma)) if np.isfinite(rec.gamma).any() else float("nan"),
        "min_obstacle_distance": (
            float(rec.obstacle_distance.min())
            if rec.obstacle_distance is not None
            else float("nan")
        ),
        "latency": rec.latency,
        "status_counts": {str(s): int(c) for s, c in zip(statuses, counts, strict=True)},
    }


def _pair_columns(scene: Scene, models) -> list[int]:
    """The index in ``scene.arm_pairs`` of each model's arm pair."""
    return [scene.arm_pairs.index(scene.arm_pair(list(m.arms))) for m in models]


def run_episode(
    scene: Scene,
    controller,
    episode: Episode,
    settings: EpisodeSettings | None = None,
    *,
    sca: bool = True,
    models: Sequence = (),
    ground_truth: GroundTruth | None = None,
    stepper=None,
) -> EpisodeRecord:
    """Run one episode in closed loop and record it.

    Args:
        scene: the scene.
        controller: object with ``step(q, xdot_des)`` returning ``qdot``, ``status``,
            ``gamma`` (e.g. :class:`~multiarm_sca.runtime.SelfCollisionController`).
        episode: the episode (start, targets, time limit, obstacles).
        settings: period, clearance recording and DS (default :class:`EpisodeSettings`).
        sca: whether the controller enforces the collision constraint (a label in the record).
        models: Γ models (one per arm pair) evaluated along the run when the controller does
            not report Γ (``--no-sca``), so Γ can be plotted for both runs.
        ground_truth: reusable :class:`GroundTruth` of the scene.
        stepper: what advances the loop by one control period (default
            :class:`~multiarm_sca.sim.stepper.ClosedLoopStepper`; e.g. the MuJoCo
            :class:`~multiarm_sca.sim.physics.PhysicsStepper`, reset to the episode's start
            and seed, its ``summary()`` added to the record's summary).
    """
    settings = settings or EpisodeSettings()
    dt, clearance_every = settings.dt, settings.clearance_every
    gt = ground_truth or GroundTruth(scene)
    ds = episode.make_ds(gain=settings.gain, max_speed=settings.max_speed)
    kin = scene.kinematics()
    n_steps = round(episode.duration / dt)
    n, n_arms, n_pairs = scene.n_active, len(scene.arms), len(scene.arm_pairs)
    Q = np.empty((n_steps + 1, n))
    Qd = np.empty((n_steps, n))
    H = np.empty((n_steps + 1, n_arms, 3))
    TG = np.empty((n_steps + 1, n_arms, 3))
    G = np.full((n_steps, n_pairs), np.nan)
    lat = np.empty(n_steps)
    hit = np.zeros(n_steps, dtype=bool)
    status: list[str] = []
    ct: list[float] = []
    cv: list[list[float]] = []
    pairs = scene.arm_pairs
    # the column of G each model fills (models need not cover every pair, nor in pair order)
    model_cols = _pair_columns(scene, models or [])
    ctrl_cols = _pair_columns(scene, getattr(controller, "models", None) or models or [])
    if not ctrl_cols:
        ctrl_cols = list(range(n_pairs))
    stepper = stepper or ClosedLoopStepper(scene, controller, dt)
    joint, v_max = episode.joint_target is not None, scene.velocity_limit
    q = episode.q0.astype(float).copy()
    start_episode(stepper, q, episode.seed)
    Q[0] = q
    gt_time = 0.0
    for k in range(n_steps):
        t = k * dt
        kin.update(q)
        phi = kin.features()
        X = H[k] = kin.task_positions()  # from the same FK pass
        TG[k] = ds.targets(t)
        if joint:
            q_next, res, lat[k] = stepper.advance(q, episode.joint_command(q, v_max), joint=True)
        else:
            q_next, res, lat[k] = stepper.advance(q, ds(X, t))
        qdot = np.asarray(res.qdot, dtype=float)
        gamma = np.atleast_1d(np.asarray(getattr(res, "gamma", []), dtype=float)).ravel()
        if gamma.size == len(ctrl_cols):
            G[k, ctrl_cols] = gamma
        elif models:  # Γ from the features of the FK pass above (same q)
            G[k, model_cols] = [m.gamma_from_features(phi) for m in models]
        status.append(_status_name(res.status))
        Qd[k] = qdot
        q = Q[k + 1] = q_next
        t1 = time.perf_counter()
        hit[k] = gt.collided(q)
        gt_time += time.perf_counter() - t1
        if (k + 1) % clearance_every == 0 or k == n_steps - 1:
            c = gt.clearance(q)
            ct.append((k + 1) * dt)
            cv.append([c[p] for p in pairs])
    kin.update(q)
    H[n_steps] = kin.task_positions()
    TG[n_steps] = ds.targets(n_steps * dt)
    obstacle_distance = None
    if episode.obstacles:
        # exact distance of each hand point to each sphere's true surface (not the margin)
        d = [np.linalg.norm(H - o.centre, axis=2).min(axis=1) - o.radius for o in episode.obstacles]
        obstacle_distance = np.min(d, axis=0)
    rec = EpisodeRecord(
        scenario=episode.scenario,
        seed=episode.seed,
        sca=sca,
        dt=dt,
        t=(np.arange(n_steps) + 1) * dt,
        q=Q,
        qdot=Qd,
        hands=H,
        targets=TG,
        gamma=G,
        status=np.asarray(status),
        latency=lat,
        collided=hit,
        clearance_t=np.asarray(ct),
        clearance=np.asarray(cv, dtype=float).reshape(-1, n_pairs),
        obstacle_distance=obstacle_distance,
        obstacles=tuple(episode.obstacles),
        ground_truth_time=gt_time,
        scene_name=scene.name,
        scene_fingerprint=scene.fingerprint,
    )
    rec.summary = summarize(rec)
    rec.summary.update(stepper_summary(stepper))
    rec.summary["motion"] = motion_metrics(
        Qd, dt, scene.velocity_limit, scene.acceleration_limit, scene.jerk_limit
    )
    return rec


def start_episode(stepper, q0: np.ndarray, seed: int) -> None:
    """Reset a stepper that keeps state (the physics) to an episode's start q0 and seed."""
    reset = getattr(stepper, "reset", None)
    if callable(reset):
        reset(q0, seed=seed)


def stepper_summary(stepper) -> dict:
    """What a stepper adds to an episode summary (the physics' contacts and motion)."""
    summary = getattr(stepper, "summary", None)
    return dict(summary()) if callable(summary) else {}


# --- episode files (``simulate --export``, read by ``view --episode``) ----------------------

#: arrays of an episode file, each as in :class:`EpisodeRecord`
EPISODE_KEYS = ("t", "q", "hands", "targets", "gamma", "collided", "clearance_t", "clearance", "dt")
#: the scene the episode ran on (written since the files record it; older files have neither)
SCENE_KEYS = ("scene_name", "scene_fingerprint")
#: how far a stored q may lie past a joint limit [rad or m] (the stepper clips onto them)
EPISODE_LIMIT_TOL = 1e-6

log = logging.getLogger(__name__)
_warned_unrecorded: set[str] = set()


class EpisodeFileError(SimulationError):
    """An episode file cannot be read, is not an episode, or does not fit the scene it is read
    for (the message names the file and the problem)."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = " ".join(str(problem).split())  # one line, whatever the reader said
        super().__init__(f"episode file {path}: {self.problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem))


def episode_arrays(rec: EpisodeRecord) -> dict[str, np.ndarray]:
    """The arrays of ``rec``'s episode file (see :func:`read_episode_file`)."""
    return {
        "t": rec.t,
        "q": rec.q,
        "qdot": rec.qdot,
        "hands": rec.hands,
        "targets": rec.targets,
        "gamma": rec.gamma,
        "status": rec.status.astype(str),
        "latency": rec.latency,
        "collided": rec.collided,
        "clearance_t": rec.clearance_t,
        "clearance": rec.clearance,
        "dt": np.asarray(rec.dt, dtype=float),
        "scene_name": np.asarray(rec.scene_name),
        "scene_fingerprint": np.asarray(rec.scene_fingerprint),
    }


def write_episode_file(path: str | Path, rec: EpisodeRecord) -> Path:
    """Write ``rec`` as a compressed ``.npz`` at ``path`` (atomically: nothing is left of a
    failed write). Returns the path."""
    from multiarm_sca.files import write_npz

    return write_npz(Path(path), episode_arrays(rec), compressed=True)


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    from multiarm_sca.runtime.archive import read_npz_arrays
    from multiarm_sca.runtime.errors import ModelFormatError

    if not path.is_file():
        raise EpisodeFileError(path, "not found" if not path.exists() else "is not a file")
    try:
        is_zip = zipfile.is_zipfile(path)
    except OSError as exc:
        raise EpisodeFileError(path, f"cannot be read ({exc.strerror or exc})") from None
    if not is_zip:
        raise EpisodeFileError(
            path, "not an episode file (npz); write one with `multiarm-sca simulate --export DIR`"
        )
    try:
        return read_npz_arrays(path)
    except ModelFormatError as exc:
        raise EpisodeFileError(path, f"not a readable episode file (npz): {exc.problem}") from None


def _numeric(path: Path, key: str, a: np.ndarray) -> np.ndarray:
    if a.dtype.kind not in "biuf":
        raise EpisodeFileError(path, f"'{key}' holds {a.dtype} values, expected numbers")
    return a


def _finite(path: Path, key: str, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise EpisodeFileError(path, f"'{key}' is not finite at index {first}")


def read_episode_file(path: str | Path, scene: Scene) -> dict[str, np.ndarray]:
    """The arrays of an episode file, checked against each other and against ``scene``:

    - it is an npz with every key of :data:`EPISODE_KEYS`, numeric;
    - the scene it records (name and fingerprint) is ``scene``; a file without them (written
      before they were recorded) gets one warning and the shape checks alone;
    - ``t`` (K,) with K ≥ 1, strictly increasing; ``dt`` a finite number > 0; ``q``, ``hands``,
      ``targets`` (K + 1, ...), ``collided`` (K,), ``gamma`` (K, ...), ``clearance`` one row
      per ``clearance_t`` entry (each mismatch named as such, before the scene's sizes);
    - ``q`` (K + 1, n_active) finite and within the joint limits; the positions finite.

    Raises:
        EpisodeFileError: naming the file and the first problem found.
    """
    path = Path(path)
    arr = _read_arrays(path)
    missing = [k for k in EPISODE_KEYS if k not in arr]
    if missing:
        raise EpisodeFileError(
            path,
            f"not an exported episode (missing {', '.join(missing)}); write one with "
            "`multiarm-sca simulate --export DIR`",
        )
    _check_scene(path, arr, scene)
    a = {k: _numeric(path, k, arr[k]) for k in EPISODE_KEYS}
    dt = a["dt"]
    if dt.size != 1 or not (np.isfinite(dt).all() and float(dt.ravel()[0]) > 0):
        raise EpisodeFileError(path, f"dt must be one finite number > 0 [s], got {dt.ravel()[:3]}")
    t = a["t"]
    if t.ndim != 1 or len(t) == 0:
        raise EpisodeFileError(path, f"t has shape {t.shape}: the episode has no step")
    _finite(path, "t", t)
    if len(t) > 1 and not (np.diff(t) > 0).all():
        raise EpisodeFileError(path, "t is not strictly increasing")
    K = len(t)
    rows = {"q": K + 1, "hands": K + 1, "targets": K + 1, "collided": K, "gamma": K}
    for key, n in rows.items():
        x = a[key]
        if x.ndim == 0 or x.shape[0] != n:
            have = "a scalar" if x.ndim == 0 else f"{x.shape[0]} rows"
            raise EpisodeFileError(
                path, f"t has {K} steps, so {key} needs {n} rows ({key} {x.shape}: {have})"
            )
    M = len(a["clearance_t"]) if a["clearance_t"].ndim == 1 else -1
    if M < 0 or a["clearance"].ndim != 2 or a["clearance"].shape[0] != M:
        raise EpisodeFileError(
            path,
            f"clearance {a['clearance'].shape} needs one row per clearance_t entry "
            f"(clearance_t {a['clearance_t'].shape})",
        )
    if a["gamma"].ndim != 2 or a["collided"].ndim != 1:
        raise EpisodeFileError(
            path,
            f"gamma {a['gamma'].shape} must be (K, pairs) and collided {a['collided'].shape} (K,)",
        )
    n_arms = len(scene.arms)
    need = {
        "q": (K + 1, scene.n_active),
        "hands": (K + 1, n_arms, 3),
        "targets": (K + 1, n_arms, 3),
    }
    for key, shape in need.items():
        if a[key].shape != shape:
            raise EpisodeFileError(
                path, f"{key} has shape {a[key].shape}, scene '{scene.name}' needs {shape}"
            )
    for key in ("q", "hands", "targets", "clearance_t"):
        _finite(path, key, a[key])
    q = a["q"].astype(float)
    over = np.maximum(scene.lower - q, q - scene.upper)
    if (over > EPISODE_LIMIT_TOL).any():
        k, j = (int(i) for i in np.unravel_index(np.argmax(over), over.shape))
        raise EpisodeFileError(
            path,
            f"q[{k}] of joint '{scene.joint_names[j]}' is {q[k, j]:.6g}, {over[k, j]:.3g} past "
            f"its limits [{scene.lower[j]:.6g}, {scene.upper[j]:.6g}]",
        )
    return {**arr, **a}


def _check_scene(path: Path, arr: dict[str, np.ndarray], scene: Scene) -> None:
    if not all(k in arr for k in SCENE_KEYS):
        if str(path) not in _warned_unrecorded:
            _warned_unrecorded.add(str(path))
            log.warning(
                "episode file %s records no scene (written by an older version): only its "
                "shapes are checked against scene '%s'",
                path,
                scene.name,
            )
        return
    name, fingerprint = (arr[k] for k in SCENE_KEYS)
    if name.dtype.kind != "U" or fingerprint.dtype.kind != "U" or name.ndim or fingerprint.ndim:
        raise EpisodeFileError(path, "scene_name and scene_fingerprint must be strings")
    if str(fingerprint) != scene.fingerprint:
        raise EpisodeFileError(
            path,
            f"recorded on scene '{name}' ({str(fingerprint)[:12]}), not on '{scene.name}' "
            f"({scene.fingerprint[:12]}): view it with that scene",
        )
