"""The pink barrier adapter: Γ of the shipped panda-pair model as a ``pink.barriers.Barrier``,
in a pink IK loop whose tasks pull the two hands onto one point."""

from __future__ import annotations

import numpy as np
import pytest

pink = pytest.importorskip("pink", reason="the pink extra is not installed")
qpsolvers = pytest.importorskip("qpsolvers")

from multiarm_sca.adapters.pink import GammaBarrier  # noqa: E402
from multiarm_sca.runtime import ControllerError, load_model  # noqa: E402

DT = 0.01
STEPS = 150
LEVEL = 2.0


def _solver() -> str:
    solvers = qpsolvers.available_solvers
    return "proxqp" if "proxqp" in solvers else solvers[0]


def _start(scene, model) -> np.ndarray:
    """The middle of the joint ranges with joint 1 of each arm turned by 0.6 rad (at the
    middle the hands touch)."""
    q = 0.5 * (scene.lower + scene.upper)
    for arm in scene.arms:
        q[np.arange(scene.n_active)[arm.index][0]] += 0.6
    assert model.gamma(q) > LEVEL
    return q


def _ik_loop(scene, barriers) -> tuple[list[float], float, np.ndarray]:
    """Γ per step, the final hand distance and the visited configurations (scene order) of a
    pink IK loop pulling both hands to the midpoint between them."""
    from pink import Configuration, solve_ik
    from pink.tasks import FrameTask

    model = load_model("panda-pair", scene)
    q0 = scene.to_pinocchio(_start(scene, model)[None])[0]
    conf = Configuration(scene.model, scene.model.createData(), q0)
    frames = [arm.task_frame for arm in scene.arms]
    p = [conf.get_transform_frame_to_world(f).translation.copy() for f in frames]
    mid = 0.5 * (p[0] + p[1])
    tasks = []
    for f in frames:
        task = FrameTask(f, position_cost=1.0, orientation_cost=0.0)
        target = conf.get_transform_frame_to_world(f).copy()
        target.translation = mid
        task.set_target(target)
        tasks.append(task)
    probe = GammaBarrier([model], scene.model, level=1.0)  # reads Γ of pink's configuration
    gammas, visited = [], []
    for _ in range(STEPS):
        v = solve_ik(conf, tasks, DT, solver=_solver(), barriers=barriers, safety_break=False)
        conf.integrate_inplace(v, DT)
        gammas.append(float(probe.gamma(conf)[0]))
        visited.append(probe.scene_q(conf))
    hands = [conf.get_transform_frame_to_world(f).translation for f in frames]
    return gammas, float(np.linalg.norm(hands[0] - hands[1])), np.array(visited)


def test_gamma_barrier_keeps_gamma_above_its_level_in_pink_ik(panda_pair):
    from multiarm_sca.sampling import CollisionLabeller

    barrier = GammaBarrier([load_model("panda-pair", panda_pair)], panda_pair.model, LEVEL, 5.0)
    free, free_dist, _ = _ik_loop(panda_pair, [])
    held, held_dist, visited = _ik_loop(panda_pair, [barrier])
    # without the barrier the hands meet and Γ falls through the boundary
    assert min(free) < 1.0 and free_dist < 0.01
    # with it Γ never goes below its level (up to the first-order error of 0.01 s steps through
    # a curved Γ), the barrier is active (Γ reaches the level) and the hands stay apart
    assert LEVEL - 0.05 <= min(held) <= LEVEL + 0.1, min(held)
    assert held_dist > 0.02
    # and the exact meshes agree: no visited configuration is collided
    assert (CollisionLabeller(panda_pair).label(visited) == 1).all()
    assert barrier.dim == 1


def test_gamma_barrier_jacobian_is_the_gradient_of_the_barrier(panda_pair):
    from pink import Configuration

    model = load_model("panda-pair", panda_pair)
    barrier = GammaBarrier([model], panda_pair.model, level=1.0)
    rng = np.random.default_rng(3)
    q = rng.uniform(panda_pair.lower + 0.2, panda_pair.upper - 0.2)
    conf = Configuration(panda_pair.model, panda_pair.model.createData(), q)
    J = barrier.compute_jacobian(conf)
    h = barrier.compute_barrier(conf)
    eps = 1e-6
    fd = np.zeros_like(J)
    for k in range(panda_pair.model.nv):
        dq = np.zeros(panda_pair.model.nv)
        dq[k] = eps
        c2 = Configuration(panda_pair.model, panda_pair.model.createData(), q + dq)
        fd[0, k] = (barrier.compute_barrier(c2)[0] - h[0]) / eps
    assert J.shape == (1, panda_pair.model.nv)
    np.testing.assert_allclose(J, fd, atol=1e-4 * max(1.0, np.abs(J).max()))
    np.testing.assert_allclose(h, [model.gamma(q) - 1.0])


def test_gamma_barrier_refuses_bad_settings(panda_pair):
    model = load_model("panda-pair", panda_pair)
    with pytest.raises(ControllerError, match="level must be"):
        GammaBarrier([model], panda_pair.model, level=0.5)
    with pytest.raises(ControllerError, match="at least one"):
        GammaBarrier([], panda_pair.model)
    names = [n.replace("/", "_") for n in panda_pair.joint_names]
    with pytest.raises(ControllerError, match="is not in the model"):
        GammaBarrier([model], panda_pair.model, joint_names=names)
