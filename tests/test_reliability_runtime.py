"""Reliability of the runtime: a controller shared between threads, step inputs of every type,
settings, clearance sources that return non-finite values."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.runtime.nearfield import NearField

TWIST = np.array([[0.05, 0.0, 0.02, 0.0, 0.0, 0.1], [-0.05, 0.01, 0.0, 0.0, 0.1, 0.0]])
#: q̇ of one input computed after different warm starts agree to the solver's accuracy
#: (eps_abs 1e-9 on a strictly convex QP whose Hessian is ≥ 1e-3·I: 1e-6 rad/s is loose)
QDOT_ATOL = 1e-6


@pytest.fixture(scope="module")
def near_field(panda_pair):
    return NearField(panda_pair)


def _inputs(scene, count: int, seed: int) -> list[np.ndarray]:
    """Every third q near home (near-field rows active; the QP often needs the fallback, whose
    q̇ depends on the warm start), the others with the arms turned apart (first joints ∓0.85
    rad: no rows, the control QP solved in a few iterations, its q̇ unique)."""
    rng = np.random.default_rng(seed)
    apart = np.zeros(scene.n_active)
    apart[scene.arms[0].index.start], apart[scene.arms[1].index.start] = -0.85, 0.85
    return [
        scene.home
        + (0.0 if k % 3 == 0 else rng.choice([-1.0, 1.0]) * apart)
        + 0.05 * rng.standard_normal(scene.n_active)
        for k in range(count)
    ]


def _shared_run(scene, native: bool, threads: int, steps: int, resets: bool, seed: int):
    """``threads`` threads stepping one controller (and, with ``resets``, one more resetting
    it all the while); returns the controller, each thread's inputs and results."""
    ctrl = SelfCollisionController(scene, [], near_field=NearField(scene), twist=True,
                                   native=native)  # fmt: skip
    inputs = [_inputs(scene, steps, seed + t) for t in range(threads)]
    results: list[list] = [[] for _ in range(threads)]
    errors: list[BaseException] = []
    start = threading.Barrier(threads + resets)
    done = threading.Event()

    def stepper(t: int) -> None:
        try:
            start.wait()
            results[t] = [ctrl.step(q, TWIST) for q in inputs[t]]
        except BaseException as exc:  # reported by the main thread
            errors.append(exc)

    def resetter() -> None:
        start.wait()
        while not done.is_set():
            ctrl.reset()

    workers = [threading.Thread(target=stepper, args=(t,)) for t in range(threads)]
    extra = [threading.Thread(target=resetter)] if resets else []
    for w in workers + extra:
        w.start()
    for w in workers:
        w.join()
    done.set()
    for w in extra:
        w.join()
    assert not errors, errors
    return ctrl, inputs, results


def _check_against_one_thread(scene, native: bool, inputs, results) -> None:
    ref = SelfCollisionController(scene, [], near_field=NearField(scene), twist=True,
                                  native=native)  # fmt: skip
    for qs, got in zip(inputs, results, strict=True):
        assert len(got) == len(qs)
        for k, (q, res) in enumerate(zip(qs, got, strict=True)):
            ref.reset()
            want = ref.step(q, TWIST)
            assert res.near_pairs == want.near_pairs
            lo, hi = ref.velocity_box(q)
            assert np.all(res.qdot >= lo) and np.all(res.qdot <= hi)
            if k % 3:  # arms apart: the unique solution of the control QP
                assert res.status == want.status == "solved", (res.solver, want.solver)
                np.testing.assert_allclose(res.qdot, want.qdot, atol=QDOT_ATOL)


def _shared_case(scene, native: bool, threads: int, steps: int, resets: bool, seed: int):
    ctrl, inputs, results = _shared_run(scene, native, threads, steps, resets, seed)
    if native:
        assert ctrl.compiled, ctrl.compiled_reason
    _check_against_one_thread(scene, native, inputs, results)


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
@pytest.mark.parametrize("threads", [2, 4])
def test_threads_sharing_a_controller_get_single_thread_results(panda_pair, native, threads):
    """Steps from several threads are served one after the other: no crash, no mixed buffers
    (each result is the step of a single-threaded controller at the same input)."""
    _shared_case(panda_pair, native, threads, steps=15, resets=False, seed=10 * threads)


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_reset_from_another_thread_while_stepping(panda_pair, native):
    _shared_case(panda_pair, native, threads=2, steps=15, resets=True, seed=7)


@pytest.mark.slow
@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_threads_sharing_a_controller_1000_runs(panda_pair, native):
    for run in range(1000):
        _shared_case(panda_pair, native, threads=2 + run % 3, steps=3, resets=run % 2 == 1,
                     seed=run)  # fmt: skip
