"""DS modulation: obstacle Γ and normals, the modulation matrix, weights, eigenvalues."""

from __future__ import annotations

import numpy as np
import pytest

from _modulation_helpers import all_shapes, star2d, star3d, star_radius
from multiarm_sca.runtime.modulation import (
    ConstantTwist,
    Cuboid,
    DimensionError,
    Ellipsoid,
    LimitCycleDS,
    LinearDS,
    ModulatedDS,
    ObstacleSpecError,
    ObstacleState,
    Sphere,
    StarShaped,
    apply_modulation,
    build_basis,
    build_modulation_matrix,
    build_obstacle,
    directional_weighted_sum,
    inverse_distance_weights,
    product_weights,
    tangent_basis,
)
from multiarm_sca.scene.errors import MultiarmScaError


# ----------------------------------------------------------------- obstacles
def test_sphere_gamma_closed_form():
    s = Sphere([1.0, 2.0, 3.0], 0.5, margin=2.0)
    X = np.array([[2.0, 2.0, 3.0], [1.0, 2.0, 3.5], [1.0, 4.0, 3.0]])
    # Γ = ‖x − c‖ / (η R)
    np.testing.assert_allclose(s.gamma(X), [1.0, 0.5, 2.0])
    np.testing.assert_allclose(s.normal(X), [[1, 0, 0], [0, 0, 1], [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(s.reference_point, [1, 2, 3])


@pytest.mark.parametrize("dim", [2, 3, 4])
@pytest.mark.parametrize("boundary", [False, True])
def test_gradient_matches_finite_differences(dim, boundary):
    shapes = all_shapes(dim, boundary)
    rng = np.random.default_rng(dim)
    for o in shapes:
        X = o.center + rng.normal(size=(40, dim)) * 1.5
        _, grad = o.gamma_and_gradient(X)
        h = 1e-6
        fd = np.stack(
            [(o.gamma(X + h * e) - o.gamma(X - h * e)) / (2 * h) for e in np.eye(dim)], axis=1
        )
        np.testing.assert_allclose(grad, fd, rtol=2e-5, atol=2e-5, err_msg=type(o).__name__)


@pytest.mark.parametrize("dim", [2, 3])
def test_gamma_is_one_on_the_surface_and_monotone_along_rays(dim):
    rng = np.random.default_rng(3)
    for o in all_shapes(dim):
        U = rng.normal(size=(64, dim))
        U /= np.linalg.norm(U, axis=1)[:, None]
        # bisection along rays from the centre for the surface point: then Γ(c + s u) = s/s*
        lo, hi = np.zeros(64), np.full(64, 10.0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            inside = o.gamma(o.center + mid[:, None] * U) < 1.0
            lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
        s_star = 0.5 * (lo + hi)
        for k in (0.5, 1.0, 2.0, 7.0):
            g = o.gamma(o.center + (k * s_star)[:, None] * U)
            np.testing.assert_allclose(g, k, rtol=1e-9, err_msg=type(o).__name__)
        # the normal points into the free space: n·u > 0 for a star-shaped obstacle
        n = o.normal(o.center + s_star[:, None] * U)
        assert np.min(np.einsum("ij,ij->i", n, U)) > 0.05


def test_star_polar_surface_and_fd_gradient_agree():
    star = star2d(orientation=0.0)
    th = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    P = np.stack([np.cos(th), np.sin(th)], 1) * star_radius(th)[:, None]
    np.testing.assert_allclose(star.gamma(P), 1.0, atol=1e-12)
    fd_star = StarShaped([0.0, 0.0], lambda U: star_radius(np.arctan2(U[:, 1], U[:, 0])))
    X = 1.7 * P
    np.testing.assert_allclose(fd_star.normal(X), star.normal(X), atol=1e-6)


def test_boundary_is_inverted():
    b = Ellipsoid([0.0, 0.0], [2.0, 1.0], boundary=True, margin=2.0)  # η shrinks a boundary
    X = np.array([[0.5, 0.0], [1.0, 0.0], [0.0, 0.25], [2.0, 0.0]])
    np.testing.assert_allclose(b.gamma(X), [2.0, 1.0, 2.0, 0.5])
    np.testing.assert_allclose(b.normal(X[1:2]), [[-1.0, 0.0]])  # into the free space


def test_cuboid_is_close_to_a_box():
    box = Cuboid([0.0, 0.0, 0.0], [1.0, 0.5, 0.25], power=8)
    # face centres on the surface, a corner of the box outside, a corner at 0.85 inside
    faces = np.array([[1, 0, 0], [0, 0.5, 0], [0, 0, -0.25]], dtype=float)
    np.testing.assert_allclose(box.gamma(faces), 1.0)
    corner = np.array([[1.0, 0.5, 0.25]])
    assert 1.0 < box.gamma(corner)[0] < 3 ** (1 / 16) + 1e-12
    assert box.gamma(0.85 * corner)[0] < 1.0


def test_invalid_parameters_raise_project_errors():
    with pytest.raises(ObstacleSpecError):
        Sphere([0, 0], -1.0)
    with pytest.raises(ObstacleSpecError):
        Sphere([0, 0], 1.0, reactivity=0.0)
    with pytest.raises(ObstacleSpecError):
        Sphere([0, 0], 1.0, repulsion=0.5)
    with pytest.raises(ObstacleSpecError):
        Cuboid([0, 0], [1, 1], power=0.5)
    with pytest.raises(ObstacleSpecError):
        Ellipsoid([0, 0, 0], [1, 1, 1], orientation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ObstacleSpecError):
        StarShaped([0, 0], lambda U: -np.ones(U.shape[0]))
    with pytest.raises(DimensionError):
        Sphere([0.0], 1.0)
    with pytest.raises(DimensionError):
        ModulatedDS(LinearDS([0, 0]), [Sphere([0, 0], 1.0), Sphere([0, 0, 0], 1.0)])
    with pytest.raises(ObstacleSpecError) as err:
        ModulatedDS(LinearDS([0, 0]), [], basis="polar")
    assert isinstance(err.value, MultiarmScaError)
    with pytest.raises(DimensionError):
        Sphere([0, 0], 1.0).gamma(np.zeros((3, 3)))


def test_motion_moves_and_rotates_the_obstacle():
    m = ConstantTwist([1.0, 0.0, 0.0], velocity=[0.0, 2.0, 0.0], angular_velocity=[0, 0, np.pi])
    box = Cuboid([0.0, 0.0, 0.0], [1.0, 0.2, 0.2], motion=m)
    box.at_time(0.5)
    np.testing.assert_allclose(box.center, [1.0, 1.0, 0.0])
    # after a quarter turn about z the long axis lies along y
    np.testing.assert_allclose(box.gamma(np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0]])), [1, 5])
    # rigid-body velocity v + ω × (x − c)
    np.testing.assert_allclose(box.point_velocity(np.array([[2.0, 1.0, 0.0]])), [[0, 2 + np.pi, 0]])
    box.set_state(ObstacleState([0.0, 0.0, 0.0]))
    assert not box.is_moving


# ----------------------------------------------------------------- modulation matrix
@pytest.mark.parametrize("dim", [2, 3, 5])
def test_closed_form_equals_explicit_E_D_Einv(dim):
    rng = np.random.default_rng(11)
    N = rng.normal(size=(30, dim))
    N /= np.linalg.norm(N, axis=1)[:, None]
    R = N + 0.6 * rng.normal(size=(30, dim))
    R /= np.linalg.norm(R, axis=1)[:, None]
    R[np.einsum("ij,ij->i", N, R) < 0] *= -1
    T = tangent_basis(N)
    np.testing.assert_allclose(
        np.einsum("nij,nik->njk", T, T), np.tile(np.eye(dim - 1), (30, 1, 1)), atol=1e-12
    )
    np.testing.assert_allclose(np.einsum("ni,nij->nj", N, T), 0, atol=1e-12)
    E = build_basis(N, R)
    np.testing.assert_allclose(E[:, :, 0], R)
    lam0, lam_t = rng.uniform(-1, 1, 30), rng.uniform(1, 2, 30)
    M = build_modulation_matrix(N, R, lam0, lam_t)
    F = rng.normal(size=(30, dim))
    np.testing.assert_allclose(
        apply_modulation(F, N, R, lam0, lam_t), np.einsum("nij,nj->ni", M, F), atol=1e-10
    )
    # eigen-pairs: M r = λ₀ r, M e = λ_t e
    np.testing.assert_allclose(np.einsum("nij,nj->ni", M, R), lam0[:, None] * R, atol=1e-10)
    np.testing.assert_allclose(
        np.einsum("nij,njk->nik", M, T), lam_t[:, None, None] * T, atol=1e-10
    )


def test_single_obstacle_modulation_values():
    ds = ModulatedDS(LinearDS([0.0, 0.0]), [Sphere([2.0, 0.0], 1.0)], basis="normal")
    # x = (4, 0): Γ = 2, f = (−4, 0) along −n: λ₀ = 1 − 1/2
    np.testing.assert_allclose(ds.velocity([4.0, 0.0]), [-2.0, 0.0])
    assert ds.evaluate(np.empty((0, 2))).shape == (0, 2)
    x = np.array([3.0, 0.5])
    M = ds.modulation_matrix(x)
    np.testing.assert_allclose(M @ -x, ds.velocity(x))
    g = np.hypot(1.0, 0.5)
    n = np.array([1.0, 0.5]) / g
    e = np.array([-n[1], n[0]])
    np.testing.assert_allclose(M, (1 - 1 / g) * np.outer(n, n) + (1 + 1 / g) * np.outer(e, e))


@pytest.mark.parametrize("tail_effect", [True, False])
def test_explicit_product_matrix_matches_evaluate(tail_effect):
    obs = all_shapes(3)
    nominal = LinearDS([4.0, 4.0, 4.0])
    ds = ModulatedDS(nominal, obs, tail_effect=tail_effect)
    rng = np.random.default_rng(8)
    X = rng.normal(size=(40, 3)) * 2.0
    X = X[ds.gammas(X).min(axis=1) > 1.0][:20]
    assert len(X) == 20
    for x in X:
        M = ds.modulation_matrix(x)
        np.testing.assert_allclose(M @ nominal(x), ds.velocity(x), atol=1e-11)


@pytest.mark.parametrize("basis", ["normal", "reference"])
def test_modulation_vanishes_far_away(basis):
    obs = [
        Sphere([0.0, 0.0, 0.0], 1.0),
        Ellipsoid([3.0, 0.0, 0.0], [0.5, 1.0, 0.3], reactivity=2.0),
    ]
    ds = ModulatedDS(LinearDS([0.0, -9.0, 0.0]), obs, basis=basis)
    for dist, tol in ((1e2, 0.5), (1e4, 1e-2), (1e6, 1e-3)):
        x = np.array([dist, dist, -dist]) / np.sqrt(3)
        err = np.linalg.norm(ds.modulation_matrix(x) - np.eye(3), 2)
        # ‖M − I‖ = O(Σ 1/Γ^{1/ρ}) with Γ ≈ dist / axis
        assert err < tol
        assert err < 6 * sum(1 / (o.gamma(x)[0] ** (1 / o.reactivity)) for o in obs)


@pytest.mark.parametrize("tail_effect", [True, False])
@pytest.mark.parametrize("basis", ["normal", "reference"])
def test_velocities_towards_the_obstacle_are_always_modulated(tail_effect, basis):
    """λ₀ for every velocity towards the obstacle, whatever ρ and the repulsion c.

    The reference library lets such velocities through unmodulated when the repulsion is
    above 1; here nᵀ(M f) = (1 − c/Γ^{1/ρ}) nᵀf exactly, so the normal component is removed
    (c = 1) or reversed (c > 1) on the surface."""
    rng = np.random.default_rng(5)
    star = star2d()
    X = star.center + rng.normal(size=(200, 2))
    g0 = star.gamma(X)
    X = star.center + (X - star.center) * (rng.uniform(1.0, 1.5, 200) / g0)[:, None]
    n = star.normal(X)
    F = rng.normal(size=(200, 2))
    F[np.einsum("ij,ij->i", n, F) > 0] *= -1  # all towards the obstacle
    gam = star.gamma(X)
    for c in (1.0, 1.5, 3.0, 10.0):
        for rho in (0.3, 1.0, 2.0, 5.0):
            star.repulsion, star.reactivity = c, rho
            ds = ModulatedDS(lambda Y, F=F: F, [star], basis=basis, tail_effect=tail_effect)
            V = ds.evaluate(X)
            lam0 = 1 - c / gam ** (1 / rho)
            np.testing.assert_allclose(
                np.einsum("ij,ij->i", n, V), lam0 * np.einsum("ij,ij->i", n, F), atol=1e-9
            )
            near = gam < 1 + 1e-3
            if c > 1:
                assert np.all(np.einsum("ij,ij->i", n[near], V[near]) > 0)
    assert near.sum() > 0


def test_tail_effect_switch():
    s = Sphere([0.0, 0.0], 1.0)
    x = np.array([[1.5, 0.2]])
    n = s.normal(x)[0]
    away = np.array([[1.0, 0.3]])
    assert away[0] @ n > 0
    on = ModulatedDS(lambda X: np.repeat(away, len(X), 0), [s], tail_effect=True)
    off = ModulatedDS(lambda X: np.repeat(away, len(X), 0), [s], tail_effect=False, basis="normal")
    np.testing.assert_allclose(off.evaluate(x), away)  # no modulation once moving away
    assert np.linalg.norm(on.evaluate(x) - away) > 0.1
    # moving away is never turned towards, even with repulsion
    s.repulsion = 5.0
    assert on.evaluate(x)[0] @ n > 0


# ----------------------------------------------------------------- weights, combination
def test_product_weights():
    G = np.array([[1.0, 3.0], [2.0, 2.0], [1.5, 5.0], [1.0, 1.0]])
    W = product_weights(G)
    # two obstacles: w¹ = g²/(g¹ + g²)
    np.testing.assert_allclose(W[:3], [[1.0, 0.0], [0.5, 0.5], [4 / 4.5, 0.5 / 4.5]], atol=1e-11)
    np.testing.assert_allclose(W[3], [0.5, 0.5])
    W3 = product_weights(np.array([[2.0, 3.0, 5.0]]))
    np.testing.assert_allclose(W3[0, 0], (2 / 3) * (4 / 5))
    np.testing.assert_allclose(product_weights(np.array([[7.0]])), [[1.0]])
    np.testing.assert_allclose(inverse_distance_weights(G[:3]).sum(1), 1.0)
    np.testing.assert_allclose(inverse_distance_weights(np.array([[2.0, 3.0]])), [[2 / 3, 1 / 3]])


def test_directional_sum_keeps_a_full_weight_velocity_and_averages_angles():
    F = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    V = np.array([[[0.0, 2.0], [0.0, 2.0], [1.0, 1.0]], [[0.0, -4.0], [3.0, 0.0], [3.0, 3.0]]])
    W = np.array([[1.0, 0.0], [0.5, 0.5], [0.5, 0.5]])
    out = directional_weighted_sum(F, V, W)
    np.testing.assert_allclose(out[0], [0.0, 2.0], atol=1e-12)
    # angles π/2 and 0 → π/4, magnitudes 2 and 3 → 2.5
    np.testing.assert_allclose(out[1], 2.5 * np.array([1, 1]) / np.sqrt(2))
    np.testing.assert_allclose(out[2], [2.0, 2.0])  # f = 0: plain weighted sum


def test_directional_single_obstacle_equals_product():
    obs = [star2d()]
    X = np.random.default_rng(2).uniform(-3, 3, size=(100, 2))
    X = X[obs[0].gamma(X) > 1]
    a = ModulatedDS(LinearDS([3.0, 3.0]), obs).evaluate(X)
    b = ModulatedDS(LinearDS([3.0, 3.0]), obs, combination="directional").evaluate(X)
    np.testing.assert_allclose(a, b, atol=1e-9)


@pytest.mark.parametrize("combination", ["product", "directional"])
@pytest.mark.parametrize("basis", ["reference", "normal"])
@pytest.mark.parametrize("tail_effect", [True, False])
def test_batched_equals_single_point(combination, basis, tail_effect):
    """Up to 8 points the product runs on Python floats: it must agree with the numpy path."""
    obs = [
        *all_shapes(3)[:3],
        Sphere([2.0, 0, 0], 0.3, velocity=[0.1, 0, 0.2], repulsion=2.0, reactivity=2.0),
        Cuboid([0, 2.0, 0], [0.3, 0.2, 0.4], angular_velocity=[0.0, 1.0, 0.5], power=3),
        Sphere([0.0, 0.0, 0.0], 6.0, boundary=True),
        star3d([0.0, -2.0, 0.0]),
    ]
    ds = ModulatedDS(
        LinearDS([0.0, 0.0, 3.0], max_speed=1.0),
        obs,
        combination=combination,
        basis=basis,
        tail_effect=tail_effect,
    )
    X = np.random.default_rng(4).normal(size=(50, 3)) * 2
    V = ds.evaluate(X)
    np.testing.assert_allclose(V, np.stack([ds.velocity(x) for x in X]), atol=1e-12)
    np.testing.assert_allclose(V[:5], ds.evaluate(X[:5]), atol=1e-12)
    assert np.all(np.linalg.norm(V, axis=1) < 50)


def test_nominal_systems():
    X = np.array([[1.0, 2.0], [0.5, -1.0]])
    np.testing.assert_allclose(LimitCycleDS()(X), [[2.0, -1.0], [-1.0, -0.5 - 0.9 * 0.75]])
    lin = LinearDS(np.array([[0.0, 0.0], [1.0, 1.0]]), gain=2.0, max_speed=1.0)
    # one attractor per row; f = −2 (x − x*) capped at 1
    np.testing.assert_allclose(lin(X), [[-1.0, -2.0] / np.sqrt(5), [1.0, 4.0] / np.sqrt(17)])
    np.testing.assert_allclose(LinearDS([1.0, 1.0], gain=np.diag([1.0, 3.0]))(X[1:]), [[0.5, 6.0]])
    with pytest.raises(ObstacleSpecError):
        LinearDS([0, 0], gain=-np.eye(2))


def test_build_obstacle_from_plain_data():
    box = build_obstacle(
        {"type": "box", "center": [0.5, 0.0, 0.4], "half_sizes": [0.1, 0.2, 0.3], "margin": 1.5}
    )
    assert isinstance(box, Cuboid) and box.power == 4.0
    np.testing.assert_allclose(box.gamma(np.array([[0.65, 0.0, 0.4]])), [1.0])
    ball = build_obstacle(
        {"type": "sphere", "center": [0.0, 0.0], "radius": 0.5, "velocity": [1.0, 0.0]}
    )
    assert ball.is_moving
    ball.at_time(2.0)
    np.testing.assert_allclose(ball.center, [2.0, 0.0])
    room = build_obstacle({"type": "ellipsoid", "center": [0, 0], "axes": [2, 1], "boundary": True})
    assert room.boundary and room.gamma(np.zeros((1, 2)))[0] > 1e6
    for bad in (
        {"type": "cone", "center": [0, 0]},
        {"type": "sphere", "center": [0, 0]},
        {"type": "sphere", "center": [0, 0], "radius": 1.0, "colour": "red"},
        {"type": "sphere", "center": [0, 0], "radius": 1.0, "power": 3},
        {"type": "box", "center": [0, 0], "half_sizes": [1, -1]},
    ):
        with pytest.raises(ObstacleSpecError):
            build_obstacle(bad)
