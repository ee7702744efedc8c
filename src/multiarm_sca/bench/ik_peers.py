"""Differential-IK peers behind our controller's interface ``step(q, xdot_des)`` (q̇ in scene
order), so the episode loops (kinematic or MuJoCo) run them unchanged:

* :class:`PinkController`: pink with ``SelfCollisionBarrier`` (d_min = our margin) over every
  collision pair of a Pinocchio geometry model (the near field's convex hulls), and a
  ``FrameTask`` per hand; pink adds the model's position and velocity limits itself.
* :class:`MinkController`: mink on the scene's MuJoCo model (:mod:`multiarm_sca.sim.physics`):
  ``CollisionAvoidanceLimit`` over the arm–arm geom pairs (minimum distance = our margin,
  detection distance 15 cm), ``ConfigurationLimit``, ``VelocityLimit`` (the URDF velocity
  limits) and a ``FrameTask`` per hand.

Both track the same DS as ours: each period, each hand's target is its current pose moved by
``dt`` times the desired velocity (twist with ``twist=True``), and the IK's displacement over
``dt`` is returned as q̇. pink, qpsolvers and mink are in the ``bench`` extra (imported here, so
import this module lazily).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiarm_sca.bench.errors import PeerUnavailable

#: our controller's clearance margin [m], the peers' minimum distance
MARGIN = 0.01
#: mink's collision detection distance [m]
DETECTION_DISTANCE = 0.15


@dataclass
class PeerResult:
    """What a peer's step returns: q̇ [rad/s] (scene order) and a status."""

    qdot: np.ndarray
    status: str
    gamma: np.ndarray


def _backend(preferred: str) -> str:
    import qpsolvers

    solvers = qpsolvers.available_solvers
    return preferred if preferred in solvers else solvers[0]


class PinkController:
    """pink differential IK with ``SelfCollisionBarrier`` (see the module docstring).

    Args:
        scene: the scene (its Pinocchio model).
        geom_model: the collision geometry whose pairs the barrier keeps apart (e.g.
            ``NearField(scene).geom_model``, convex hulls).
        twist: pose tasks (orientation too) instead of positions.
        dt: control period [s].
        d_min: the barrier's minimum distance [m].
        solver: qpsolvers backend (``proxqp``; the first available if missing).
    """

    def __init__(
        self,
        scene,
        geom_model,
        twist: bool,
        dt: float = 0.002,
        d_min: float = MARGIN,
        solver: str = "proxqp",
    ):
        import pinocchio as pin
        from pink import Configuration
        from pink.barriers import SelfCollisionBarrier
        from pink.tasks import FrameTask

        self.scene, self.dt, self.twist = scene, dt, twist
        self.backend = _backend(solver)
        model = scene.model
        for arm in scene.arms:
            if sum(f.name == arm.task_frame for f in model.frames) > 1:
                raise PeerUnavailable(
                    f"pink addresses frames by name, and the task frame '{arm.task_frame}' is "
                    "also the name of another frame (a joint and a link of one name)"
                )
        self.conf = Configuration(
            model, model.createData(), pin.neutral(model), collision_model=geom_model,
            collision_data=pin.GeometryData(geom_model),
        )  # fmt: skip
        self.tasks = [
            FrameTask(a.task_frame, position_cost=1.0, orientation_cost=1.0 if twist else 0.0)
            for a in scene.arms
        ]
        self.barrier = SelfCollisionBarrier(
            n_collision_pairs=len(geom_model.collisionPairs), d_min=d_min
        )

    def reset(self) -> None:
        pass

    def step(self, q: np.ndarray, xdot: np.ndarray) -> PeerResult:
        import pinocchio as pin
        from pink import solve_ik

        qp = self.scene.to_pinocchio(q)
        self.conf.update(qp)
        for a, (arm, task) in enumerate(zip(self.scene.arms, self.tasks, strict=True)):
            M = self.conf.get_transform_frame_to_world(arm.task_frame).copy()
            M.translation = M.translation + self.dt * xdot[a, :3]
            if self.twist:
                M.rotation = pin.exp3(self.dt * xdot[a, 3:]) @ M.rotation
            task.set_target(M)
        try:
            v = solve_ik(
                self.conf, self.tasks, self.dt, solver=self.backend, barriers=[self.barrier],
                safety_break=False,
            )  # fmt: skip
            status = "solved"
        except Exception as exc:  # pink raises solver-specific errors
            v, status = np.zeros(len(q)), f"zero ({type(exc).__name__})"
        order = self.scene.order
        v = np.asarray(v, dtype=float)
        qdot = v if order.identity else v[order.perm]
        return PeerResult(qdot, status, np.zeros(0))


class MinkController:
    """mink differential IK with ``CollisionAvoidanceLimit`` on the scene's MuJoCo model (see
    the module docstring).

    Args:
        physics: the scene's :class:`~multiarm_sca.sim.physics.PhysicsModel` (its model, its
            joint addresses, the arm of each geom).
        twist: pose tasks (orientation too) instead of positions.
        dt: control period [s].
        margin: ``minimum_distance_from_collisions`` [m].
        detection: ``collision_detection_distance`` [m].
        solver: qpsolvers backend (``proxqp``; the first available if missing).
        velocity_scale: fraction of the URDF velocity limits (as our controller's box).
    """

    def __init__(
        self,
        physics,
        twist: bool,
        dt: float = 0.002,
        margin: float = MARGIN,
        detection: float = DETECTION_DISTANCE,
        solver: str = "proxqp",
        velocity_scale: float = 1.0,
    ):
        import mink

        self.physics, self.twist, self.dt = physics, twist, dt
        scene = physics.scene
        self.scene = scene
        model = physics.model
        self.backend = _backend(solver)
        self.conf = mink.Configuration(model)
        self.frames = [a.task_frame for a in scene.arms]
        self.tasks = [
            mink.FrameTask(f, "body", position_cost=1.0, orientation_cost=1.0 if twist else 0.0)
            for f in self.frames
        ]
        geoms = [
            [int(g) for g in np.flatnonzero(physics.geom_arm == a)] for a in range(len(scene.arms))
        ]
        pairs = [(geoms[a], geoms[b]) for a, b in scene.arm_pairs]
        names = [model.joint(int(j)).name for j in model.dof_jntid[physics.dof_adr]]
        velocity = velocity_scale * np.asarray(scene.velocity_limit, dtype=float)
        self.limits = [
            mink.ConfigurationLimit(model),
            mink.VelocityLimit(model, dict(zip(names, velocity.tolist(), strict=True))),
            mink.CollisionAvoidanceLimit(
                model,
                geom_pairs=pairs,
                minimum_distance_from_collisions=margin,
                collision_detection_distance=detection,
            ),
        ]
        self._qpos = model.qpos0.copy()
        self._SE3, self._SO3 = mink.SE3, mink.SO3

    def reset(self) -> None:
        pass

    def step(self, q: np.ndarray, xdot: np.ndarray) -> PeerResult:
        import mink

        self._qpos[self.physics.qpos_adr] = q
        self.conf.update(self._qpos)
        for a, (frame, task) in enumerate(zip(self.frames, self.tasks, strict=True)):
            T = self.conf.get_transform_frame_to_world(frame, "body")
            rotation = T.rotation()
            if self.twist:
                rotation = self._SO3.exp(self.dt * np.asarray(xdot[a, 3:], dtype=float)) @ rotation
            task.set_target(
                self._SE3.from_rotation_and_translation(
                    rotation, T.translation() + self.dt * np.asarray(xdot[a, :3], dtype=float)
                )
            )
        try:
            v = mink.solve_ik(self.conf, self.tasks, self.dt, self.backend, limits=self.limits)
            status = "solved"
        except Exception as exc:  # mink's NoSolutionFound and the solvers' errors
            return PeerResult(np.zeros(len(q)), f"zero ({type(exc).__name__})", np.zeros(0))
        return PeerResult(np.asarray(v, dtype=float)[self.physics.dof_adr], status, np.zeros(0))
