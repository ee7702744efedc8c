"""Property: no input knocks the controller out of its normal operation.

``step`` is driven with random joint vectors and commands of every shape and type (lists,
float32, integers; complex, booleans, strings, object arrays, ragged nesting: refused), finite
(also huge, also a little or far past the limits) and non-finite; so is the near field's
``clearance_and_grad``. After any input the next normal step is
``solved`` in a normal number of solver iterations, and no step returns a non-finite q̇ or one
outside the velocity box. The default run draws a few hundred inputs; ``pytest -m slow`` draws
10 000 (the issue's bar), and ``pytest -m latency -s`` times the recovery.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from _input_strategies import of_every_type, real_array
from _runtime_helpers import synthetic_model_file
from multiarm_sca.runtime import ControllerError, GammaModel, SelfCollisionController
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import JointVectorError
from multiarm_sca.scene.joints import LIMIT_TOL

NORMAL = np.array([[0.05, 0.0, 0.02], [-0.05, 0.01, 0.0]])
#: solver iterations a normal step may take after a bad input: a cold start of the normal
#: step takes 10 at home (measured); the bound allows a cold start from a far warm start
MAX_NORMAL_ITERATIONS = 40


@pytest.fixture(scope="module")
def ctrl(panda_pair):
    mf = synthetic_model_file(panda_pair, np.random.default_rng(3), n_sv=200, bias=2.0)
    model = GammaModel.from_model_file(panda_pair, mf)
    c = SelfCollisionController(panda_pair, [model])
    first = c.step(panda_pair.home, NORMAL)
    assert first.status == "solved" and first.iterations <= MAX_NORMAL_ITERATIONS
    return c


ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
HUGE = st.sampled_from([1e300, -1e300, 1e6, -1e6, 1e30, 5e-324, -0.0, 1.7e308])
SHAPES = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=15)


def _any_array(shape=SHAPES):
    return hnp.arrays(np.float64, shape, elements=st.one_of(ANY_FLOAT, HUGE))


@st.composite
def joint_vectors(draw, scene):
    """q of the right shape near or past the limits, or anything at all."""
    kind = draw(st.sampled_from(["past", "inside", "wild", "any shape"]))
    n = scene.n_active
    if kind == "any shape":
        return draw(_any_array())
    if kind == "wild":
        return draw(_any_array((n,)))
    u = draw(hnp.arrays(np.float64, (n,), elements=st.floats(0, 1)))
    q = scene.lower + u * (scene.upper - scene.lower)
    if kind == "past":
        j = draw(st.integers(0, n - 1))
        excess = 10.0 ** draw(st.floats(-12, 1))
        q[j] = scene.lower[j] - excess if draw(st.booleans()) else scene.upper[j] + excess
    return q


@st.composite
def commands(draw, n_arms):
    kind = draw(st.sampled_from(["right shape", "any shape", "scaled normal"]))
    if kind == "any shape":
        return draw(_any_array())
    if kind == "scaled normal":
        return NORMAL * draw(st.one_of(HUGE, st.floats(-1e9, 1e9)))
    return draw(_any_array((n_arms, 3)))


def _refused(value, shape) -> bool:
    """What ``step`` must refuse: not real numbers, the wrong shape, not finite."""
    arr = real_array(value)
    return arr is None or arr.shape != shape or not bool(np.all(np.isfinite(arr)))


def _check_one(ctrl, q, x) -> None:
    scene = ctrl.scene
    bad_q = _refused(q, (scene.n_active,))
    bad_x = _refused(x, NORMAL.shape)
    try:
        res = ctrl.step(q, x)
    except JointVectorError:
        assert bad_q  # raises only for types, shapes and non-finite values
    except ControllerError:
        assert bad_x and not bad_q
    else:
        assert not (bad_q or bad_x)
        assert np.all(np.isfinite(res.qdot))
        q_in, _ = scene.limits.clamp(q)
        lo, hi = ctrl.velocity_box(q_in)
        assert np.all(res.qdot >= lo) and np.all(res.qdot <= hi)
        assert 0.0 < res.command_scale <= 1.0
    after = ctrl.step(scene.home, NORMAL)
    assert after.status == "solved", after.solver
    assert after.iterations <= MAX_NORMAL_ITERATIONS
    assert np.all(np.isfinite(after.qdot))


def _property(ctrl, data) -> None:
    q, _ = data.draw(of_every_type(joint_vectors(ctrl.scene)), label="q")
    x, _ = data.draw(of_every_type(commands(len(ctrl.scene.arms))), label="xdot_des")
    _check_one(ctrl, q, x)


FAST = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
SLOW = settings(
    max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow],
    database=None,
)  # fmt: skip


@FAST
@given(data=st.data())
def test_no_input_knocks_the_controller_out(ctrl, data):
    _property(ctrl, data)


@pytest.mark.slow
@SLOW
@given(data=st.data())
def test_no_input_knocks_the_controller_out_10k(ctrl, data):
    _property(ctrl, data)


BAD_INPUTS = {
    "command 1e300": (None, np.full((2, 3), 1e300)),
    "command -1e300": (None, np.full((2, 3), -1e300)),
    "command 1e6 m/s": (None, np.full((2, 3), 1e6)),
    "command NaN": (None, np.full((2, 3), np.nan)),
    "command inf": (None, np.full((2, 3), np.inf)),
    "command of shape (6,)": (None, np.zeros(6)),
    "q 5e-9 past a limit": ("past", 5e-9),
    "q 1e-4 past a limit": ("past", 1e-4),
    "q 0.1 past a limit": ("past", 0.1),
    "q NaN": ("nan", None),
    "q of shape (7,)": ("short", None),
}


def _bad_q(scene, how, excess):
    q = scene.home.copy()
    if how == "past":
        q[3] = scene.upper[3] + excess
    elif how == "nan":
        q[3] = np.nan
    elif how == "short":
        q = q[:7]
    return q


@pytest.mark.latency
def test_after_any_single_bad_input_the_next_100_steps_are_normal(ctrl):
    """After each bad input: 100 normal steps, all ``solved``; prints their p99 wall-clock and
    CPU time (the issue's bar: p99 under 1 ms)."""
    scene = ctrl.scene
    print(f"\n{'input':<24} {'statuses':<14} {'median wall [µs]':>17} {'p99 wall [µs]':>14} "
          f"{'p99 CPU [µs]':>13}")  # fmt: skip
    for name, (how, value) in BAD_INPUTS.items():
        q = scene.home if how is None else _bad_q(scene, how, value)
        x = NORMAL if how is not None else value
        try:
            ctrl.step(q, x)
        except (JointVectorError, ControllerError):
            pass
        wall, cpu, statuses = [], [], []
        for _ in range(100):
            t0, c0 = time.perf_counter(), time.thread_time()
            r = ctrl.step(scene.home, NORMAL)
            cpu.append(time.thread_time() - c0)
            wall.append(time.perf_counter() - t0)
            statuses.append(str(r.status))
        p99w, p99c = np.percentile(wall, 99) * 1e6, np.percentile(cpu, 99) * 1e6
        summary = ",".join(f"{s} {statuses.count(s)}" for s in sorted(set(statuses)))
        medw = np.median(wall) * 1e6
        print(f"{name:<24} {summary:<14} {medw:17.1f} {p99w:14.1f} {p99c:13.1f}")
        assert statuses == ["solved"] * 100
        assert p99c < 1000.0


@pytest.fixture(scope="module")
def near_field(panda_pair):
    return NearField(panda_pair)


def _near_field_property(nf, data) -> None:
    scene = nf.scene
    q, _ = data.draw(of_every_type(joint_vectors(scene)), label="q")
    arr = real_array(q)
    inside = not _refused(q, (scene.n_active,)) and bool(
        np.all((arr >= scene.lower - LIMIT_TOL) & (arr <= scene.upper + LIMIT_TOL))
    )
    try:
        d, grad = nf.clearance_and_grad(q)
    except JointVectorError:
        assert not inside  # refused: of another type or shape, not finite, past a limit
    else:
        assert inside
        assert not math.isnan(d) and d > -math.inf and grad.shape == (scene.n_active,)
        assert np.all(np.isfinite(grad))


@FAST
@given(data=st.data())
def test_no_input_gets_a_wrong_answer_from_the_near_field(near_field, data):
    _near_field_property(near_field, data)


@pytest.mark.slow
@SLOW
@given(data=st.data())
def test_no_input_gets_a_wrong_answer_from_the_near_field_10k(near_field, data):
    _near_field_property(near_field, data)
