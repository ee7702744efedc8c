"""Reliability of the runtime: a controller shared between threads, step inputs of every type,
settings, clearance sources that return non-finite values."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from multiarm_sca.runtime import ControllerError, SelfCollisionController
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.runtime.settings import ControllerSettings
from multiarm_sca.scene import JointVectorError

NORMAL = np.array([[0.05, 0.0, 0.02], [-0.05, 0.01, 0.0]])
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
    # limits=False: with the joint limits a step depends on the previous command, so threads
    # interleaving their commands could not be compared with one thread's
    ctrl = SelfCollisionController(scene, [], near_field=NearField(scene), twist=True,
                                   native=native, limits=False)  # fmt: skip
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
                                  native=native, limits=False)  # fmt: skip
    for qs, got in zip(inputs, results, strict=True):
        assert len(got) == len(qs)
        for k, (q, res) in enumerate(zip(qs, got, strict=True)):
            ref.reset()
            want = ref.step(q, TWIST)
            assert res.near_pairs == want.near_pairs
            lo, hi = ref.velocity_box(q)
            assert np.all(res.qdot >= lo) and np.all(res.qdot <= hi)
            if k % 3:  # arms apart: the unique solution of the control QP
                # solved (``colliding``: solved with the arms in contact, turned inwards)
                assert res.status == want.status and res.ok, (res.solver, want.solver)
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


# ------------------------------------------------------------------ clearance sources
class _Source:
    """A clearance source returning a fixed d [m] and a fixed gradient."""

    def __init__(self, scene, d: float):
        self.d, self.grad = d, np.ones(scene.n_active)

    def clearance_and_grad(self, q):
        return self.d, self.grad


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
@pytest.mark.parametrize("d", [-math.inf, math.nan])
def test_an_undefined_clearance_stops_the_arms(panda_pair, native, d):
    """d = −inf or NaN is no distance: status ``zero`` (as for a non-finite Γ), never a
    ``solved`` step whose clearance row was silently relaxed; the next normal step solves."""
    ctrl = SelfCollisionController(panda_pair, [], clearance=[_Source(panda_pair, d)],
                                   native=native)  # fmt: skip
    res = ctrl.step(panda_pair.home, NORMAL)
    assert res.status == "zero" and res.solver == "non-finite d"
    assert not res.qdot.any()
    ctrl.sources[0].d = 0.05
    assert ctrl.step(panda_pair.home, NORMAL).status == "solved"


# ------------------------------------------------------------------ settings
@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("tol", math.nan, "tol must be a finite number > 0"),
        ("tol", -1.0, "tol must be a finite number > 0"),
        ("eps_abs", math.nan, "eps_abs must be a finite number > 0"),
        ("eps_abs", 0.0, "eps_abs must be a finite number > 0"),
        ("rho", math.inf, "rho must be a finite number > 0"),
        ("dt", 0.002 + 0.0j, r"dt must be a real number, got \(0.002\+0j\) \(complex\)"),
        ("k", True, "k must be a real number, got True"),
        ("k", "10", "k must be a real number"),
        ("twist", "no", "twist must be True or False, got 'no'"),
        ("twist", 1, "twist must be True or False"),
        ("keep_duals", None, "keep_duals must be True or False"),
        ("margin", -0.01, r"margin must be a finite number ≥ 0 \[m\]"),
        ("margin", math.nan, "margin must be a finite number"),
        ("pair_margins", [0.01], "pair_margins must map arm pairs to margins"),
        ("pair_margins", {"left,right": math.inf}, r"pair_margins\['left,right'\]"),
        ("weights", math.nan, "weights must be a finite number"),
        ("weights", [1.0, math.nan], "weights must be finite"),
        ("weights", [1j] * 14, "weights must be real numbers, got complex"),
        ("velocity_scale", 1.5, r"velocity_scale must be a finite number in \(0, 1\]"),
        ("precision", "float16", "precision must be one of"),
        ("max_task_speed", -2.0, "max_task_speed must be a finite number > 0"),
        ("q_tolerance", math.inf, "q_tolerance must be a finite number ≥ 0"),
    ],
)
def test_bad_settings_are_refused_naming_the_setting(panda_pair, option, value, message):
    with pytest.raises(ControllerError, match=message):
        SelfCollisionController(panda_pair, [], **{option: value})
    with pytest.raises(ControllerError, match=message):
        ControllerSettings(**{option: value})


def test_numpy_scalars_are_settings_like_floats(panda_pair):
    """np.float32(0.01) is 0.01 read in float32 (0.0099999998): a margin ≥ 0, kept as the
    float64 of that value; numpy integers and booleans are accepted too."""
    s = ControllerSettings(margin=np.float32(0.01), k=np.int64(5), twist=np.bool_(True))
    assert type(s.margin) is float and s.margin == pytest.approx(0.01, abs=1e-8)
    assert type(s.k) is float and s.k == 5.0 and s.twist is True
    ctrl = SelfCollisionController(panda_pair, [], settings=s)
    assert ctrl.step(panda_pair.home, np.zeros((2, 6))).status == "solved"


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"arm_pairs": []}, "arm_pairs must be None"),
        ({"max_rows": 2.5}, "max_rows must be an integer"),
        ({"max_rows": 0}, "max_rows must be ≥ 1"),
        ({"activation": math.nan}, r"activation must be a finite number > 0 \[m\]"),
    ],
)
def test_bad_near_field_options_are_refused(panda_pair, options, message):
    with pytest.raises(ControllerError, match=message):
        NearField(panda_pair, **options)


def test_near_field_rows_are_capped_to_the_geometry_pairs(panda_pair):
    """max_rows = 10**6 used to allocate terabytes (MemoryError); no more rows than pairs."""
    nf = NearField(panda_pair, max_rows=10**6)
    assert nf.max_rows == len(panda_pair.collision_pairs)
    ctrl = SelfCollisionController(panda_pair, [], near_field=nf)
    assert np.all(np.isfinite(ctrl.step(panda_pair.home, NORMAL).qdot))


# ------------------------------------------------------------------ inputs of every type
@pytest.mark.parametrize(
    ("q", "message"),
    [
        ("abc", "q must be real numbers, got strings"),
        ([0.0] * 13 + ["a"], "q must be real numbers, got strings"),
        ([[0.0] * 7, [0.0] * 6], "q is not an array of numbers"),
        (np.zeros(14, complex), "q must be real numbers, got complex"),
        (np.zeros(14, bool), "q must be real numbers, got booleans"),
        (np.array([0.0] * 14, dtype=object), "q must be real numbers, got values of dtype object"),
        ([None] * 14, "q must be real numbers"),
        (np.full(14, np.nan), "q is not finite"),
        (np.zeros(13), r"q has shape \(13,\)"),
    ],
)
@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_joint_vectors_of_every_type(panda_pair, q, message, native):
    ctrl = SelfCollisionController(panda_pair, [], native=native)
    with pytest.raises(JointVectorError, match=message):
        ctrl.step(q, NORMAL)
    assert ctrl.step(panda_pair.home, NORMAL).status == "solved"


@pytest.mark.parametrize(
    ("x", "message"),
    [
        ("abc", "xdot_des must be real numbers, got strings"),
        ([[0.1, 0.0, 0.0], [0.0, 0.0]], "xdot_des is not an array of numbers"),
        (np.zeros((2, 3), complex), "xdot_des must be real numbers, got complex"),
        (np.zeros((2, 3), bool), "xdot_des must be real numbers, got booleans"),
        (np.zeros((2, 3), object), "xdot_des must be real numbers, got values of dtype object"),
        (np.full((2, 3), np.inf), "xdot_des is not finite"),
        (np.zeros(6), r"xdot_des has shape \(6,\)"),
    ],
)
@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
def test_commands_of_every_type(panda_pair, x, message, native):
    ctrl = SelfCollisionController(panda_pair, [], native=native)
    with pytest.raises(ControllerError, match=message):
        ctrl.step(panda_pair.home, x)
    assert ctrl.step(panda_pair.home, NORMAL).status == "solved"


def test_real_inputs_of_other_types_are_converted(panda_pair):
    """Lists, float32 and integer arrays are real numbers: the same step as float64 (without
    the joint limits, whose state would make a repeated step differ)."""
    ctrl = SelfCollisionController(panda_pair, [], limits=False)
    want = ctrl.step(panda_pair.home, NORMAL).qdot
    for q, x in [
        (list(panda_pair.home), NORMAL.tolist()),
        (panda_pair.home.astype(np.float32).astype(np.float64), NORMAL.astype(np.float32)),
        (panda_pair.home, np.zeros((2, 3), dtype=np.int32) + NORMAL.astype(int)),
    ]:
        res = ctrl.step(q, x)
        assert res.status == "solved"
    np.testing.assert_allclose(ctrl.step(list(panda_pair.home), NORMAL.tolist()).qdot, want,
                               atol=QDOT_ATOL)  # fmt: skip


@pytest.mark.parametrize(
    "q", [np.full(14, np.nan), np.full(14, 100.0), np.zeros(13), np.zeros(14, complex)]
)
def test_the_near_field_refuses_bad_joint_vectors(panda_pair, near_field, q):
    """NaN or 100 rad used to give (+inf, 0): "nothing near"."""
    with pytest.raises(JointVectorError):
        near_field.clearance_and_grad(q)
    with pytest.raises(JointVectorError):
        near_field.evaluate(q)
