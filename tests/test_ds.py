"""Nominal task-space DS: convergence against the closed form, speed cap, moving targets,
modulation around an external obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from multiarm_sca.runtime.ds import DSError, LinearDS, TargetTrajectory, TaskSpaceDS, cap_speed


def integrate(ds, x0, T, dt=1e-3, t0=0.0):
    """Explicit Euler of ẋ = ds(x, t); returns (times, states)."""
    xs = [np.asarray(x0, dtype=float)]
    for k in range(round(T / dt)):
        xs.append(xs[-1] + dt * ds(xs[-1], t0 + k * dt))
    return np.arange(len(xs)) * dt, np.asarray(xs)


def test_linear_ds_matches_closed_form_without_cap():
    target = np.array([0.5, -0.2, 0.4])
    ds = LinearDS(TargetTrajectory.constant(target), gain=2.0, max_speed=np.inf)
    x0 = np.array([0.1, 0.3, 0.2])
    t, X = integrate(ds, x0, 2.0, dt=1e-4)
    exact = target + (x0 - target) * np.exp(-2.0 * t)[:, None]
    assert np.abs(X - exact).max() < 1e-4  # Euler error O(dt)


def test_anisotropic_gain_converges_and_rejects_bad_gain():
    A = np.array([[3.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    ds = LinearDS(TargetTrajectory.constant([0, 0, 0]), gain=A, max_speed=np.inf)
    _, X = integrate(ds, [1.0, -1.0, 0.5], 10.0, dt=1e-3)
    assert np.linalg.norm(X[-1]) < 1e-3
    with pytest.raises(DSError):
        LinearDS(TargetTrajectory.constant([0, 0, 0]), gain=-np.eye(3))
    with pytest.raises(DSError):
        LinearDS(TargetTrajectory.constant([0, 0, 0]), gain=np.array([[1.0, 2.0], [0.0, 1.0]]))
    with pytest.raises(DSError):
        LinearDS(TargetTrajectory.constant([0, 0, 0]), max_speed=0.0)


def test_speed_cap_bounds_speed_keeps_direction_and_still_converges():
    target = np.array([0.6, 0.0, 0.5])
    ds = LinearDS(TargetTrajectory.constant(target), gain=3.0, max_speed=0.25)
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (500, 3))
    V = ds(X)
    speed = np.linalg.norm(V, axis=1)
    assert speed.max() <= 0.25 + 1e-12
    far = np.linalg.norm(X - target, axis=1) > 0.25 / 3.0
    assert np.allclose(speed[far], 0.25)  # saturated far away
    unit = -(X - target) / np.linalg.norm(X - target, axis=1, keepdims=True)
    assert np.allclose(V / speed[:, None], unit)
    # from 1 m away: saturated travel (1 − 1/12) m at 0.25 m/s, then exponential decay
    x0 = target + np.array([1.0, 0.0, 0.0])
    t, X = integrate(ds, x0, 6.0, dt=1e-3)
    d = np.linalg.norm(X - target, axis=1)
    t_sat = (1.0 - 0.25 / 3.0) / 0.25
    k = int(np.searchsorted(-d, -0.25 / 3.0))
    assert t[k] == pytest.approx(t_sat, abs=2e-3)
    # then Euler on the linear part: d ← (1 − a·dt) d per step
    assert d[-1] == pytest.approx(d[k] * (1 - 3.0 * 1e-3) ** (len(d) - 1 - k), rel=1e-9)
    assert np.allclose(cap_speed(np.zeros((2, 3)), 0.1), 0.0)


def test_sampled_target_interpolates_and_holds():
    tr = TargetTrajectory.from_samples([0.0, 1.0, 3.0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]])
    assert np.allclose(tr.position(-1.0), [0, 0, 0])
    assert np.allclose(tr.position(0.25), [0.25, 0, 0])
    assert np.allclose(tr.position(2.0), [1, 1, 0])
    assert np.allclose(tr.position(10.0), [1, 2, 0])
    assert np.allclose(tr.velocity(0.5), [1, 0, 0])
    assert np.allclose(tr.velocity(2.5), [0, 1, 0])
    assert np.allclose(tr.velocity(5.0), 0)
    with pytest.raises(DSError):
        TargetTrajectory.from_samples([0.0, 0.0], [[0, 0, 0], [1, 0, 0]])
    with pytest.raises(DSError):
        TargetTrajectory.from_samples([0.0, 1.0], [[0, 0, 0]])


def test_moving_target_is_tracked_with_the_expected_lag():
    """Target moving at constant velocity u below the cap: without feed-forward the DS lags by
    u / a in steady state; with feed-forward the lag vanishes."""
    u = np.array([0.1, 0.0, 0.0])
    tr = TargetTrajectory.from_function(lambda t: np.array([0.2, 0.1, 0.3]) + u * t)
    for ff, lag in ((False, 0.1 / 2.0), (True, 0.0)):
        ds = LinearDS(tr, gain=2.0, max_speed=1.0, feedforward=ff)
        t, X = integrate(ds, tr.position(0.0), 6.0, dt=1e-3)
        err = tr.position(t[-1]) - X[-1]
        assert err[0] == pytest.approx(lag, abs=1e-3)
        assert np.abs(err[1:]).max() < 1e-9
    assert np.allclose(tr.velocity(1.0), u, atol=1e-8)


def test_task_space_ds_stacks_arms_and_checks_shape():
    a = LinearDS(TargetTrajectory.constant([0.0, 0.0, 0.0]), gain=1.0, max_speed=10.0)
    b = LinearDS(TargetTrajectory.constant([1.0, 0.0, 0.0]), gain=2.0, max_speed=10.0)
    ds = TaskSpaceDS([a, b])
    X = np.array([[0.1, 0.0, 0.0], [0.5, 0.0, 0.0]])
    assert np.allclose(ds(X), [[-0.1, 0, 0], [1.0, 0, 0]])
    assert np.allclose(ds.targets(0.0), [[0, 0, 0], [1, 0, 0]])
    with pytest.raises(DSError):
        ds(X[:1])


def test_modulated_hand_never_enters_the_obstacle_and_reaches_its_target():
    """A hand point driven straight through a sphere: with the modulated DS it goes around
    (Γ_obstacle > 1 along the whole path) and still reaches the target behind it."""
    from multiarm_sca.runtime.modulation import Sphere

    centre, radius = np.array([0.5, 0.0, 0.4]), 0.08
    start, goal = np.array([0.2, 0.003, 0.4]), np.array([0.8, 0.0, 0.4])
    ds = TaskSpaceDS(
        [LinearDS(TargetTrajectory.constant(goal), gain=3.0, max_speed=0.3)],
        obstacles=[Sphere(centre, radius)],
    )
    _, X = integrate(lambda x, t: ds(x[None], t)[0], start, 6.0, dt=2e-3)
    d = np.linalg.norm(X - centre, axis=1)
    assert d.min() > radius
    assert np.linalg.norm(X[-1] - goal) < 5e-3
    assert np.linalg.norm(np.diff(X, axis=0), axis=1).max() <= 0.3 * 2e-3 + 1e-12  # cap kept
    # without the obstacle the same start goes straight through the sphere
    plain = LinearDS(TargetTrajectory.constant(goal), gain=3.0, max_speed=0.3)
    _, Y = integrate(plain, start, 6.0, dt=2e-3)
    assert np.linalg.norm(Y - centre, axis=1).min() < radius
