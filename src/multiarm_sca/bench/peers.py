"""The peers timed beside our step, at one collision-free configuration: exact coal distances
between the arms (meshes and convex hulls), scikit-learn ``SVC.decision_function`` with the same
number of support vectors, one step of pink's ``SelfCollisionBarrier`` IK and one of mink's
``CollisionAvoidanceLimit`` IK on the scene's MuJoCo model (imported lazily: pink, mink and
qpsolvers are in the ``bench`` extra, mujoco in ``physics``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from multiarm_sca.bench.errors import PeerUnavailable
from multiarm_sca.bench.timing import time_calls


def convex_scene(scene):
    """The same scene with convex hulls of every collision mesh (a new Scene)."""
    from multiarm_sca.scene import Scene

    spec = dataclasses.replace(
        scene.spec, geometry=dataclasses.replace(scene.spec.geometry, mode="convex")
    )
    return Scene(spec)


def time_coal_distance(scene, q: np.ndarray, pair: tuple[int, int], repeats: int):
    """Exact distances (coal via ``pin.computeDistances``) of every geometry pair between the
    two arms of ``pair`` at q: placements update + distances."""
    import pinocchio as pin

    from multiarm_sca.sampling.labeller import pair_geometry_model

    gm = pair_geometry_model(scene, pair)
    data = scene.model.createData()
    gdata = pin.GeometryData(gm)
    qp = scene.to_pinocchio(q)

    def call() -> None:
        pin.computeDistances(scene.model, data, gm, gdata, qp)

    stats = time_calls(call, repeats)
    call()
    stats["min_distance"] = float(min(r.min_distance for r in gdata.distanceResults))
    stats["pairs"] = len(gm.collisionPairs)
    return stats


def time_svc(n_sv: int, n_features: int, repeats: int, seed: int = 0) -> dict[str, float]:
    """scikit-learn ``SVC.decision_function`` on one sample, for an RBF SVC with about
    ``n_sv`` support vectors (fitted on random labels so that nearly every point is one)."""
    from sklearn.svm import SVC

    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n_sv, n_features))
    y = np.where(rng.random(n_sv) < 0.5, -1, 1)
    svc = SVC(C=1e3, gamma=1.0 / n_features).fit(X, y)
    x = rng.normal(size=(1, n_features))
    stats = time_calls(lambda: svc.decision_function(x), repeats)
    stats["n_support"] = int(svc.support_vectors_.shape[0])
    return stats


def time_pink(scene_convex, q: np.ndarray, repeats: int, dt: float = 0.002) -> dict[str, Any]:
    """One step of pink IK with ``SelfCollisionBarrier`` over every collision pair of the
    (convex) scene and a position ``FrameTask`` per arm: ``Configuration.update`` (FK,
    collisions, distances) + ``solve_ik``. Uses the QP backend that qpsolvers has."""
    import pinocchio as pin
    import qpsolvers
    from pink import Configuration, solve_ik
    from pink.barriers import SelfCollisionBarrier
    from pink.tasks import FrameTask

    solvers = qpsolvers.available_solvers
    backend = "proxqp" if "proxqp" in solvers else solvers[0]
    model = scene_convex.model
    gm = scene_convex.geom_model
    conf = Configuration(
        model, model.createData(), scene_convex.to_pinocchio(q), collision_model=gm,
        collision_data=pin.GeometryData(gm),
    )  # fmt: skip
    tasks = []
    for arm in scene_convex.arms:
        if sum(f.name == arm.task_frame for f in model.frames) > 1:
            raise PeerUnavailable(
                f"pink addresses frames by name, and the task frame '{arm.task_frame}' is also "
                "the name of another frame (a joint and a link of one name)"
            )
        task = FrameTask(arm.task_frame, position_cost=1.0, orientation_cost=0.0)
        target = conf.get_transform_frame_to_world(arm.task_frame).copy()
        target.translation[2] += 0.05
        task.set_target(target)
        tasks.append(task)
    barrier = SelfCollisionBarrier(n_collision_pairs=len(gm.collisionPairs), d_min=0.02)
    qp = scene_convex.to_pinocchio(q)

    def call() -> None:
        conf.update(qp)
        solve_ik(conf, tasks, dt, solver=backend, barriers=[barrier], safety_break=False)

    stats: dict[str, Any] = dict(time_calls(call, repeats))
    stats["backend"] = backend
    stats["available"] = list(solvers)
    stats["pairs"] = len(gm.collisionPairs)
    return stats


def time_mink(scene, q: np.ndarray, repeats: int, dt: float = 0.002) -> dict[str, Any]:
    """One step of mink IK on the scene's MuJoCo model (:mod:`multiarm_sca.sim.physics`):
    ``CollisionAvoidanceLimit`` over the arm–arm geom pairs (10 mm, detection 15 cm), the
    configuration and velocity limits, a position ``FrameTask`` per arm moving each hand up at
    5 cm/s: ``Configuration.update`` + ``solve_ik`` (:class:`~.ik_peers.MinkController`)."""
    from multiarm_sca.bench.ik_peers import MinkController
    from multiarm_sca.sim.physics import PhysicsModel

    ctrl = MinkController(PhysicsModel(scene), twist=False, dt=dt)
    xdot = np.zeros((len(scene.arms), 3))
    xdot[:, 2] = 0.05
    stats: dict[str, Any] = dict(time_calls(lambda: ctrl.step(q, xdot), repeats))
    stats["backend"] = ctrl.backend
    arms = ctrl.physics.geom_arm
    stats["pairs"] = int(sum(np.sum(arms == a) * np.sum(arms == b) for a, b in scene.arm_pairs))
    return stats


def free_configuration(scene_convex, clearance: float = 0.05, seed: int = 0) -> np.ndarray:
    """A seeded random configuration whose convex hulls are ``clearance`` [m] apart (then the
    meshes are too): a collision-free point for the peers."""
    from multiarm_sca.sim.ground_truth import GroundTruth

    return GroundTruth(scene_convex).free_configuration(np.random.default_rng(seed), clearance)


def time_peers(scene, n_svs: Sequence[int], repeats: int) -> dict[str, Any]:
    """Every peer of the module docstring, at one collision-free configuration."""
    pair = scene.arm_pairs[0]
    convex = convex_scene(scene)
    q = free_configuration(convex)
    peers: dict[str, Any] = {
        "coal_mesh": time_coal_distance(scene, q, pair, max(5, repeats // 20)),
        "coal_convex": time_coal_distance(convex, q, pair, repeats),
    }
    n_feat = len(scene.feature_columns(list(pair)))
    for n in n_svs:
        peers[f"svc_{n}"] = time_svc(n, n_feat, max(repeats, 200))
    peers["coal_mesh"]["repeats"] = max(5, repeats // 20)
    try:
        peers["pink"] = time_pink(convex, q, max(20, repeats // 4))
    except ImportError as exc:
        peers["pink"] = {"error": f"pink not installed ({exc}); pip install -e '.[bench]'"}
    except PeerUnavailable as exc:
        peers["pink"] = {"error": str(exc)}
    except Exception as exc:  # pink's NoSolutionFound and the like: a peer's failure, not ours
        if type(exc).__module__.split(".")[0] not in ("pink", "qpsolvers"):
            raise
        peers["pink"] = {"error": f"pink step failed at this configuration ({type(exc).__name__})"}
    try:
        peers["mink"] = time_mink(scene, q, max(20, repeats // 4))
    except ImportError as exc:
        peers["mink"] = {
            "error": f"mink or mujoco not installed ({exc}); pip install -e '.[bench,physics]'"
        }
    except Exception as exc:  # a scene MuJoCo cannot compile: the peer's limit, not ours
        from multiarm_sca.sim.errors import SimulationError

        if not isinstance(exc, SimulationError):
            raise
        peers["mink"] = {"error": str(exc)}
    return peers
