"""Closed loop of a close-work episode: pose targets (position and orientation of every hand),
twists from a pose DS, a controller with ``twist=True``, exact ground truth.

Pose DS of each arm (world frame), with the task frame at (p, R) and its target (p*, R*):

    v = cap(g·(p* − p), v_max),      ω = cap(g·log(R* Rᵀ), ω_max),

``log`` the rotation vector (Pinocchio's ``log3``). Integration and ground truth are those of
:func:`multiarm_sca.sim.episode.run_episode`: explicit Euler, clipped to the limits, the exact
mesh collision check after every step, the exact clearance every ``clearance_every`` steps and
at the end. An episode is *reached* when every hand ends within ``POSITION_TOLERANCE`` and
``ANGLE_TOLERANCE`` of its target pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from multiarm_sca.runtime.ds import cap_speed
from multiarm_sca.scene import Scene
from multiarm_sca.scene.keypoints import existing_frame_id
from multiarm_sca.sim.ground_truth import GroundTruth
from multiarm_sca.sim.metrics import motion_metrics
from multiarm_sca.sim.scenarios import PoseEpisode

#: a hand has reached its target within this distance [m] ...
POSITION_TOLERANCE = 0.01
#: ... and this angle [rad] (5°)
ANGLE_TOLERANCE = math.radians(5.0)


@dataclass
class PoseRecord:
    """Outcome of one close-work episode.

    Attributes:
        seed: the episode's seed.
        reached: every hand ended within the position and angle tolerances.
        position_error: (n_arms,) final distance to the target [m].
        angle_error: (n_arms,) final angle to the target orientation [rad].
        contact_steps: steps after which the ground truth was in contact.
        min_clearance: smallest exact clearance recorded [m].
        final_clearance: exact clearance at the final configuration [m].
        goal_clearance: exact clearance of the episode's goal configuration [m].
        latency: (K,) wall time of each ``controller.step`` [s].
        status_counts: how often each step status occurred.
        extra: what the stepper adds to the summary (the physics' contacts and motion).
        motion: :func:`~multiarm_sca.sim.metrics.motion_metrics` of the commands.
    """

    seed: int
    reached: bool
    position_error: np.ndarray
    angle_error: np.ndarray
    contact_steps: int
    min_clearance: float
    final_clearance: float
    goal_clearance: float
    latency: np.ndarray
    status_counts: dict
    extra: dict = field(default_factory=dict)
    motion: dict = field(default_factory=dict)


def _pose_errors(scene: Scene, data, q: np.ndarray, ep: PoseEpisode, fids: list[int]):
    pin.framesForwardKinematics(scene.model, data, scene.to_pinocchio(q))
    dp = np.empty((len(fids), 3))
    dr = np.empty((len(fids), 3))
    for a, fid in enumerate(fids):
        M = data.oMf[fid]
        dp[a] = ep.positions[a] - M.translation
        dr[a] = pin.log3(ep.rotations[a] @ M.rotation.T)
    return dp, dr


def run_pose_episode(
    scene: Scene,
    controller,
    episode: PoseEpisode,
    dt: float = 0.002,
    ground_truth: GroundTruth | None = None,
    gain: float = 3.0,
    max_speed: float = 0.3,
    max_angular_speed: float = 1.0,
    clearance_every: int = 25,
    stepper=None,
) -> PoseRecord:
    """Run one close-work episode in closed loop.

    Args:
        scene: the scene.
        controller: object with ``step(q, xdot_des)`` taking (n_arms, 6) twists [m/s, rad/s]
            and returning ``qdot`` and ``status``.
        episode: a :class:`~multiarm_sca.sim.scenarios.PoseEpisode`.
        dt: control period [s].
        ground_truth: reusable :class:`GroundTruth` of the scene.
        gain: DS gain g [1/s] of position and orientation.
        max_speed, max_angular_speed: caps of the DS [m/s], [rad/s].
        clearance_every: period of the exact clearance recording [steps].
        stepper: what advances the loop (default
            :class:`~multiarm_sca.sim.stepper.ClosedLoopStepper`), as in
            :func:`~multiarm_sca.sim.episode.run_episode`.
    """
    from multiarm_sca.sim.episode import start_episode, stepper_summary
    from multiarm_sca.sim.stepper import ClosedLoopStepper

    gt = ground_truth or GroundTruth(scene)
    data = scene.model.createData()
    fids = [existing_frame_id(scene.model, a.task_frame) for a in scene.arms]
    n_steps = round(episode.duration / dt)
    q = episode.q0.astype(float).copy()
    lat = np.empty(n_steps)
    commands = np.empty((n_steps, scene.n_active))
    xdot = np.empty((len(scene.arms), 6))
    contacts = 0
    clearances: list[float] = []
    statuses: dict[str, int] = {}
    stepper = stepper or ClosedLoopStepper(scene, controller, dt)
    start_episode(stepper, q, episode.seed)
    for k in range(n_steps):
        dp, dr = _pose_errors(scene, data, q, episode, fids)
        for a in range(len(fids)):
            xdot[a, :3] = cap_speed(gain * dp[a], max_speed)
            xdot[a, 3:] = cap_speed(gain * dr[a], max_angular_speed)
        q, res, lat[k] = stepper.advance(q, xdot)
        key = str(getattr(res.status, "value", res.status))
        statuses[key] = statuses.get(key, 0) + 1
        commands[k] = res.qdot
        if gt.collided(q):
            contacts += 1
        if (k + 1) % clearance_every == 0:
            clearances.append(gt.min_clearance(q))
    dp, dr = _pose_errors(scene, data, q, episode, fids)
    final = gt.min_clearance(q)
    clearances.append(final)
    pos_err = np.linalg.norm(dp, axis=1)
    ang_err = np.linalg.norm(dr, axis=1)
    return PoseRecord(
        seed=episode.seed,
        reached=bool(np.all(pos_err < POSITION_TOLERANCE) and np.all(ang_err < ANGLE_TOLERANCE)),
        position_error=pos_err,
        angle_error=ang_err,
        contact_steps=contacts,
        min_clearance=float(min(clearances)),
        final_clearance=float(final),
        goal_clearance=episode.goal_clearance,
        latency=lat,
        status_counts=statuses,
        extra=stepper_summary(stepper),
        motion=motion_metrics(
            commands, dt, scene.velocity_limit, scene.acceleration_limit, scene.jerk_limit
        ),
    )


def pose_summary(rec: PoseRecord, sca: bool) -> dict:
    """The episode summary of :func:`multiarm_sca.sim.episode.summarize` for a close-work
    record, so that :mod:`multiarm_sca.sim.metrics` tables it beside the other scenarios:
    *reached* is the pose tolerance (1 cm and 5°), ``final_distance`` the position error [m];
    close work has no stall criterion (its goals are near contact by design)."""
    reached = (rec.position_error < POSITION_TOLERANCE) & (rec.angle_error < ANGLE_TOLERANCE)
    return {
        "scenario": "close-work",
        "seed": rec.seed,
        "sca": sca,
        "collided": rec.contact_steps > 0,
        "collision_steps": rec.contact_steps,
        "first_collision_t": float("nan"),
        "final_distance": rec.position_error.tolist(),
        "final_angle": rec.angle_error.tolist(),
        "reached_arms": reached.tolist(),
        "reached": rec.reached,
        "stalled": False,
        "final_speed": float("nan"),
        "min_clearance": rec.min_clearance,
        "final_clearance": rec.final_clearance,
        "goal_clearance": rec.goal_clearance,
        "min_gamma": float("nan"),
        "min_obstacle_distance": float("nan"),
        "latency": rec.latency,
        "status_counts": dict(rec.status_counts),
        **rec.extra,
        "motion": dict(rec.motion),
    }
