"""DS modulation: the guarantees of the method, checked on integrated trajectories.

RK4 with a fixed step; fixed seeds. In continuous time the normal relative velocity on a
surface is ``λ₀ nᵀ(f − ẋ_o) = 0``, so Γ cannot cross 1: every check below asserts Γ > 1 on
every integration step of every trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from _modulation_helpers import min_gamma, point_min_gamma, star2d, star3d
from multiarm_sca.runtime.modulation import (
    ConstantTwist,
    Cuboid,
    Ellipsoid,
    LimitCycleDS,
    LinearDS,
    ModulatedDS,
    ObstacleState,
    Sphere,
    integrate,
)


def _starts(obstacles, rng, n, low, high, dim):
    X = rng.uniform(low, high, size=(4 * n, dim))
    return X[point_min_gamma(obstacles, X) > 1.05][:n]


CONVEX_2D = [
    Sphere([2.5, 0.3], 0.6),
    Ellipsoid([-1.0, 2.2], [1.0, 0.6], orientation=0.5),
    Cuboid([0.5, -2.4], [0.8, 0.5], orientation=-0.3),
]


@pytest.mark.parametrize(
    "basis,combination",
    [("reference", "product"), ("normal", "product"), ("reference", "directional")],
)
def test_trajectories_stay_outside_and_converge_2d(basis, combination):
    att = np.zeros(2)
    X0 = _starts(CONVEX_2D, np.random.default_rng(0), 60, -5, 5, 2)
    ds = ModulatedDS(
        LinearDS(att, gain=2.0, max_speed=1.0), CONVEX_2D, basis=basis, combination=combination
    )
    _, X = integrate(ds, X0, 0.02, 1000)
    assert min_gamma(CONVEX_2D, X) > 1.0
    # with the attractor outside all obstacles, every (non-saddle) trajectory converges
    assert np.max(np.linalg.norm(X[-1] - att, axis=1)) < 1e-2


def test_trajectories_stay_outside_and_converge_3d():
    obs = [
        Sphere([1.5, 0.2, 0.0], 0.5),
        Cuboid([-1.2, 0.9, 0.4], [0.4, 0.6, 0.3], orientation=np.eye(3)[[1, 2, 0]]),
        star3d([0.0, -1.8, 0.5]),
    ]
    att = np.zeros(3)
    X0 = _starts(obs, np.random.default_rng(1), 60, -4, 4, 3)
    _, X = integrate(ModulatedDS(LinearDS(att, gain=2.0, max_speed=1.0), obs), X0, 0.02, 600)
    assert min_gamma(obs, X) > 1.0
    assert np.max(np.linalg.norm(X[-1] - att, axis=1)) < 1e-2


def _surface_fixed_points(ds, star, att):
    """Zeros of the tangential modulated velocity on the part of the star's surface where the
    nominal flow points into it (where trajectories slide), just outside (Γ = 1 + 1e-9)."""
    th = np.linspace(-np.pi, np.pi, 4000)  # θ = 0 (the saddle) falls between samples
    U = np.stack([np.cos(th), np.sin(th)], 1)
    P = star.center + U * (star.radius(U) * (1 + 1e-9))[:, None]
    n = star.normal(P)
    f = -(P - att)
    V = ds.evaluate(P)
    tang = V[:, 0] * -n[:, 1] + V[:, 1] * n[:, 0]
    back = np.einsum("ij,ij->i", n, f) < 0
    s = np.sign(tang)
    change = (s[1:] != s[:-1]) & back[1:] & back[:-1]
    # flow converges to a zero where the tangential speed goes from + to − with θ
    stable = change & (s[:-1] > 0)
    return int(change.sum()), int(stable.sum())


def test_reference_basis_removes_the_spurious_attractors_of_a_star():
    star = star2d()
    att = np.array([-4.0, 0.0])
    ys = np.linspace(-2.5, 2.5, 100)  # symmetric, y = 0 (the saddle trajectory) excluded
    X0 = np.stack([np.full_like(ys, 4.0), ys], axis=1)
    stuck = {}
    for basis in ("normal", "reference"):
        ds = ModulatedDS(LinearDS(att), [star], basis=basis)
        _, X = integrate(ds, X0, 0.02, 1500)
        assert min_gamma([star], X) > 1.0
        far = np.linalg.norm(X[-1] - att, axis=1) > 1e-2
        stuck[basis] = X[-1][far]
        # stuck points are fixed points on the surface
        assert np.all(np.linalg.norm(ds.evaluate(X[-1][far]), axis=1) < 1e-4)
        assert np.all(star.gamma(X[-1][far]) < 1 + 1e-4)
        zeros, stable = _surface_fixed_points(ds, star, att)
        if basis == "normal":
            # boundary fixed points in the concave valleys facing the flow (Khansari 2012)
            assert (zeros, stable) == (5, 2)  # 2 stable valleys, 3 saddles at the tips
        else:
            assert (zeros, stable) == (1, 0)  # the single saddle on the ray from the attractor
    assert len(stuck["normal"]) == 100  # every one of them, 50 per valley
    valleys, counts = np.unique(np.round(stuck["normal"], 2), axis=0, return_counts=True)
    assert counts.tolist() == [50, 50]
    np.testing.assert_allclose(valleys[0], valleys[1] * [1, -1])  # mirror images
    # at the bottom of two valleys of the star (R = 1 − 0.35 = 0.65 there)
    np.testing.assert_allclose(np.linalg.norm(valleys, axis=1), 0.65, atol=0.02)
    assert len(stuck["reference"]) == 0
    # the saddle trajectory: from the symmetry axis the flow stops at the tip facing it
    ds = ModulatedDS(LinearDS(att), [star])
    _, X = integrate(ds, np.array([[4.0, 0.0]]), 0.02, 1500)
    np.testing.assert_allclose(X[-1, 0], [1.35, 0.0], atol=1e-6)


def _gamma_along(obstacles, T, X):
    """Min Γ of moving obstacles over the trajectory, with each obstacle at time T[k]."""
    out = np.inf
    for t, Xk in zip(T, X, strict=True):
        for o in obstacles:
            o.at_time(t)
            out = min(out, float(o.gamma(Xk).min()))
    return out


@pytest.mark.parametrize("combination", ["product", "directional"])
def test_moving_and_rotating_obstacles_are_not_penetrated(combination):
    sweep = Sphere([3.0, 0.0], 0.6, motion=ConstantTwist([3.0, 0.2], velocity=[-1.0, 0.0]))
    bar = Ellipsoid([0.0, 2.5], [1.2, 0.25], motion=ConstantTwist([0.0, 2.5], angular_velocity=1.5))
    obs = [sweep, bar]
    att = np.array([0.0, 0.0])
    rng = np.random.default_rng(3)
    X0 = np.concatenate(
        [rng.uniform(-1.5, 1.5, (40, 2)), np.array([0.0, 2.5]) + rng.uniform(-1.5, 1.5, (40, 2))]
    )
    for o in obs:
        o.at_time(0.0)
    X0 = X0[point_min_gamma(obs, X0) > 1.05]
    ds = ModulatedDS(LinearDS(att, max_speed=0.5), obs, combination=combination)
    T, X = integrate(ds, X0, 0.01, 800)
    assert len(X0) > 60
    assert _gamma_along(obs, T, X) > 1.0
    # the sweeping sphere really pushed trajectories: some moved by more than its radius
    # while it passed over the attractor region
    assert np.max(np.abs(X[:, :, 0] - X[0, :, 0])) > 0.6
    # without modulation the same starts are run over
    plain = ModulatedDS(LinearDS(att, max_speed=0.5), [])
    T, X = integrate(lambda Y, t: plain.evaluate(Y), X0, 0.01, 800)
    assert _gamma_along(obs, T, X) < 0.5


def test_moving_and_rotating_obstacles_3d_hand_points():
    """Task-space case: hand points at ≤ 0.3 m/s towards targets, a ball crossing their paths
    and a box next to them that spins about z for 2.5 s and then stops, with safety margins;
    once the obstacles are gone or at rest, the hands converge to their targets."""
    ball = Sphere(
        [0.5, 0.25, 0.4],
        0.08,
        margin=1.25,
        motion=ConstantTwist([0.5, 0.25, 0.4], velocity=[0.0, -0.25, 0.0]),
    )
    spin = ConstantTwist([0.5, -0.25, 0.3], angular_velocity=[0.0, 0.0, 2.0])

    def spin_then_stop(t: float) -> ObstacleState:
        s = spin(min(t, 2.5))
        return s if t < 2.5 else ObstacleState(s.position, orientation=s.orientation)

    box = Cuboid([0.5, -0.25, 0.3], [0.12, 0.04, 0.1], margin=1.1, motion=spin_then_stop)
    obs = [ball, box]
    rng = np.random.default_rng(6)
    hands = np.array([0.25, 0.0, 0.4]) + rng.uniform(-0.1, 0.1, (30, 3))
    targets = np.array([0.75, 0.0, 0.35]) + rng.uniform(-0.1, 0.1, (30, 3))
    ds = ModulatedDS(LinearDS(targets, gain=2.0, max_speed=0.3), obs)
    T, X = integrate(ds, hands, 0.005, 1000)
    assert _gamma_along(obs, T, X) > 1.0
    assert np.max(np.linalg.norm(X[-1] - targets, axis=1)) < 1e-2
    # the ball crossed the straight paths: without modulation some hands are hit
    plain = ModulatedDS(LinearDS(targets, gain=2.0, max_speed=0.3), [])
    T, Xp = integrate(lambda Y, t: plain.evaluate(Y), hands, 0.005, 1000)
    assert _gamma_along(obs, T, Xp) < 1.0


def test_enclosed_trajectories_never_leave_their_boundary():
    room = Ellipsoid([0.0, 0.0], [3.0, 2.0], boundary=True)
    pillar = Sphere([1.0, 0.6], 0.4)
    att = np.array([5.0, 0.0])  # outside the room: the nominal flow pushes out
    X0 = _starts([room, pillar], np.random.default_rng(4), 80, -3, 3, 2)
    ds = ModulatedDS(LinearDS(att, max_speed=1.0), [room, pillar])
    _, X = integrate(ds, X0, 0.02, 1000)
    assert min_gamma([room, pillar], X) > 1.0
    # they end at the boundary point closest to the attractor
    np.testing.assert_allclose(X[-1], np.tile([3.0, 0.0], (len(X0), 1)), atol=1e-2)
    # with the attractor inside, they converge to it
    ds = ModulatedDS(LinearDS([-1.5, -0.5], max_speed=1.0), [room, pillar])
    _, X = integrate(ds, X0, 0.02, 1000)
    assert min_gamma([room, pillar], X) > 1.0
    assert np.max(np.linalg.norm(X[-1] - [-1.5, -0.5], axis=1)) < 1e-2


def test_limit_cycle_keeps_cycling_around_two_obstacles():
    obs = [Sphere([2.0, 0.0], 0.4), Ellipsoid([-0.8, -2.55], [0.5, 0.3], orientation=0.4)]
    rng = np.random.default_rng(5)
    X0 = _starts(obs, rng, 20, -2.5, 2.5, 2)
    ds = ModulatedDS(LimitCycleDS(), obs)
    dt, n = 0.01, 4000  # 40 s, about 6 periods of the nominal cycle (6.63 s)
    _, X = integrate(ds, X0, dt, n)
    assert min_gamma(obs, X) > 1.0
    late = X[n // 2 :]
    turns = np.abs(
        np.diff(np.unwrap(np.arctan2(late[..., 1], late[..., 0]), axis=0), axis=0).sum(0)
    )
    turns /= 2 * np.pi
    assert np.all(turns > 2.5)  # ≥ 2.5 turns in the last 20 s: still cycling
    assert np.min(np.linalg.norm(late, axis=2)) > 0.8  # not collapsed onto a fixed point
    # the cycle is deformed: it passes outside the sphere that sits on the nominal cycle
    assert np.max(late[..., 0]) > 2.35
    # ... which the nominal cycle runs through, as through the ellipse
    _, Xn = integrate(lambda Y, t: LimitCycleDS()(Y), X0, dt, n)
    assert all(o.gamma(Xn[n // 2 :].reshape(-1, 2)).min() < 0.5 for o in obs)
