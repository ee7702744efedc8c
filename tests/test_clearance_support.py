"""The support-gap geometry of the learned clearance d̂: a tight lower bound of the hull
distances, the exact gradient through the direction search, pruning that changes nothing,
the calibration map and its rule, and the capsule files of earlier versions."""

import zipfile

import numpy as np
import pytest

from _learning_helpers import fit_small_clearance, near_surface_clearance
from multiarm_sca.learning.clearance import (
    apply_knots,
    body_pair_targets,
    calibration_knots,
    calibration_offset,
    clearance_metrics,
    fit_clearance,
    hull_points,
    pair_inputs,
    support_inputs,
)
from multiarm_sca.runtime import ClearanceModel, ModelFormatError, load_model, save_model
from multiarm_sca.runtime.model_file import model_checksum
from multiarm_sca.runtime.support_gap import (
    default_cones,
    direction_jacobian,
    orthonormal_frame,
    support_gap,
)
from multiarm_sca.scene.bodies import body_pairs, scene_bodies


@pytest.fixture(scope="module")
def data(panda_pair):
    return near_surface_clearance(panda_pair, 37, 300)


@pytest.fixture(scope="module")
def fitted(panda_pair, data):
    return fit_small_clearance(panda_pair, data[0])


def test_support_gap_is_a_tight_lower_bound_of_the_hull_distances(panda_pair, data):
    Q, _ = data
    Q = Q[:80]
    bodies = scene_bodies(panda_pair)
    pairs = body_pairs(panda_pair, bodies, (0, 1))
    T = body_pair_targets(panda_pair, Q, 0.2, (0, 1), pairs)
    inp = pair_inputs(
        panda_pair, Q, bodies.segments, bodies.radius, bodies.points, bodies.joint, pairs
    )
    rows = (inp.cap_d < 0.2) & (T < 0.2)
    g = support_inputs(panda_pair, Q, bodies, pairs, hull_points(bodies), default_cones(), rows)
    assert np.all(g[rows] <= T[rows] + 1e-9)  # a lower bound, contact or not
    assert np.all(inp.cap_d[rows] <= T[rows] + 1e-9)  # as the capsules
    near = rows & (T < 0.05)
    err_g = (T - g)[near]
    err_c = (T - inp.cap_d)[near]
    assert near.sum() > 100
    assert err_g.mean() < 0.002 and err_g.mean() < 0.1 * err_c.mean()


def test_direction_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    cones = default_cones()
    for _ in range(20):
        p = rng.normal(size=3)
        chosen = rng.integers(0, cones.shape[1], size=len(cones))
        u, J = direction_jacobian(p, cones, chosen)
        assert abs(np.linalg.norm(u) - 1.0) < 1e-12
        h = 1e-7
        fd = np.stack(
            [
                (
                    direction_jacobian(p + h * e, cones, chosen)[0]
                    - direction_jacobian(p - h * e, cones, chosen)[0]
                )
                / (2 * h)
                for e in np.eye(3)
            ],
            axis=1,
        )
        np.testing.assert_allclose(J, fd, atol=1e-6)


def test_support_gap_follows_the_chosen_directions():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(6, 30, 3)) * 0.05
    B = A + rng.normal(size=(6, 1, 3)) * 0.3
    u0 = B.mean(1) - A.mean(1)
    gap, u, ia, ib, chosen = support_gap(
        A, B, u0 / np.linalg.norm(u0, axis=1)[:, None], default_cones()
    )
    for n in range(6):
        un, _ = direction_jacobian(u0[n], default_cones(), chosen[:, n])
        np.testing.assert_allclose(un, u[n], atol=1e-12)
        assert gap[n] == pytest.approx(u[n] @ B[n, ib[n]] - u[n] @ A[n, ia[n]], abs=1e-12)
    e1, e2 = orthonormal_frame(u)
    np.testing.assert_allclose(np.cross(e1, e2), u, atol=1e-12)


def _brute_force(model: ClearanceModel, q: np.ndarray) -> float:
    """min over every pair of g_k + r_k, calibrated, capped: no pruning."""
    R, t = model._placements(model.scene.limits.check(q), False)
    pi, pj = model._pi, model._pj
    centre = np.einsum("bij,bj->bi", R, model._centre) + t
    u0 = centre[pj] - centre[pi]
    u0 /= np.linalg.norm(u0, axis=1)[:, None]
    A = np.einsum("nij,nkj->nki", R[pi], model._hull[pi]) + t[pi][:, None]
    B = np.einsum("nij,nkj->nki", R[pj], model._hull[pj]) + t[pj][:, None]
    g = support_gap(A, B, u0, model._cones)[0]
    Pj = np.einsum("nij,nkj->nki", R[pj], model._pts[pj]) + t[pj][:, None]
    xloc = np.einsum("nki,nij->nkj", Pj - t[pi][:, None], R[pi])
    x = np.concatenate([xloc.reshape(len(pi), 12), g[:, None]], axis=1)
    r, _ = model._residual(np.arange(len(pi)), x)
    return min(model.calibrate(float(np.min(g + r)))[0], model.cap)


def test_pruning_gives_the_minimum_over_all_pairs(panda_pair, fitted, data):
    Q, _ = data
    model = ClearanceModel(panda_pair, fitted.model_file)
    for q in Q[200:260]:
        assert model.clearance(q) == pytest.approx(_brute_force(model, q), abs=1e-12)


def test_support_model_gradient_is_exact_and_beats_its_geometry(panda_pair, fitted, data):
    Q, clr = data
    model = ClearanceModel(panda_pair, fitted.model_file)
    checked = 0
    h = 1e-6
    for q in Q[200:240]:
        v, g = model.clearance_and_grad(q)
        if v >= model.cap:
            continue
        fd = np.array(
            [
                (model.clearance(q + h * e) - model.clearance(q - h * e)) / (2 * h)
                for e in np.eye(panda_pair.n_active)
            ]
        )
        if np.abs(g - fd).max() < 1e-5 * max(1.0, np.abs(g).max()):
            checked += 1
    assert checked >= 25
    mf = fitted.model_file
    geo_only = type(mf)(
        **{
            **mf.__dict__,
            "weights": np.zeros_like(mf.weights),
            "residual_bounds": np.zeros_like(mf.residual_bounds),
        }
    )
    m = clearance_metrics(model.clearance_batch(Q[:200]), clr[:200], 0.01)
    m0 = clearance_metrics(
        ClearanceModel(panda_pair, geo_only).clearance_batch(Q[:200]), clr[:200], 0.01
    )
    assert m["near_clearance_mae_mm"] < m0["near_clearance_mae_mm"] < 2.0


def test_calibration_map_keeps_the_rule_and_costs_less_than_an_offset():
    rng = np.random.default_rng(0)
    for _ in range(20):
        true = rng.uniform(-0.03, 0.08, 4000)
        raw = true + np.abs(rng.normal(0.0, rng.uniform(0.001, 0.01), 4000)) * rng.choice(
            [-1, 1], 4000, p=[0.2, 0.8]
        )
        knots, delta, width = calibration_knots(raw, true, 0.01, 0.001)
        assert delta == calibration_offset(raw, true, 0.01, 0.001)
        mapped = apply_knots(knots, raw)
        assert np.all(np.diff(mapped[np.argsort(raw)]) >= 0)  # monotone
        kept = mapped >= 0.01
        # exactly the raw values at or above τ are kept, as with the constant offset
        np.testing.assert_array_equal(kept, raw - delta >= 0.01)
        assert (true[kept] <= 0).sum() <= 0.001 * kept.sum()
        near = (true >= 0) & (true <= 0.05)
        if delta > 0:
            assert width >= delta
            err_map = np.abs(mapped - true)[near].mean()
            err_off = np.abs(raw - delta - true)[near].mean()
            assert err_map <= err_off + 1e-12  # the constant offset is one of the candidates
    exact = np.linspace(-0.02, 0.1, 500)
    knots, delta, _ = calibration_knots(exact, exact, 0.01)
    assert delta == 0.0
    np.testing.assert_allclose(apply_knots(knots, exact), exact, atol=1e-15)


def test_calibrated_model_meets_the_rule_through_the_runtime(panda_pair, fitted, data):
    """A model biased 15 mm upwards is calibrated on held-out configurations; the runtime's
    calibrated d̂ then meets the rule on them, and the knots survive the file."""
    Q, clr = data
    mf = fitted.model_file
    biased = type(mf)(**mf.__dict__)
    biased.weights = mf.weights.copy()
    biased.weights[:, -1] += 0.015
    biased.residual_bounds = mf.residual_bounds + 0.015
    model = ClearanceModel(panda_pair, biased)
    raw = model.clearance_batch(Q[200:], calibrated=False)
    before = clearance_metrics(raw, clr[200:], 0.01)
    knots, delta, _ = calibration_knots(raw, clr[200:], 0.01, 0.001)
    assert before["missed_at_margin"] > 0.001 and delta > 0.0
    biased.calibration_knots = knots
    biased.offset = delta
    calibrated = ClearanceModel(panda_pair, biased).clearance_batch(Q[200:])
    assert clearance_metrics(calibrated, clr[200:], 0.01)["missed_at_margin"] <= 0.001
    np.testing.assert_allclose(calibrated, np.minimum(apply_knots(knots, raw), 0.2), atol=1e-12)


def test_capsule_files_of_earlier_versions_still_load(tmp_path, panda_pair, data):
    Q, _ = data
    fit = fit_clearance(
        panda_pair, Q[:200], ("left", "right"), cap=0.2, n_basis=4, seed=0, geometry="capsule"
    )
    fit.model_file.offset = 0.004
    path = save_model(tmp_path / "c.npz", fit.model_file)
    with np.load(path) as z:
        assert "geometry" not in z.files and "hull_points" not in z.files
    model = load_model(path, panda_pair)
    assert model.model_file.geometry == "capsule"
    raw = model.clearance_batch(Q[200:240], calibrated=False)
    cal = model.clearance_batch(Q[200:240])
    np.testing.assert_allclose(cal, np.minimum(raw - 0.004, 0.2), atol=1e-12)


def _raw_file(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda a: a.pop("hull_points"), "missing key"),
        (lambda a: a.update(geometry=np.array("spheres")), "unknown geometry"),
        (lambda a: a.update(hull_points=a["hull_points"][:-1]), "'hull_points' has shape"),
        (lambda a: a.update(search_cones=a["search_cones"] * 2), "unit vectors"),
        (lambda a: a.update(support_bounds=a["support_bounds"][:-1]), "'support_bounds'"),
        (
            lambda a: a.update(calibration_knots=a["calibration_knots"][::-1].copy()),
            "strictly increasing",
        ),
    ],
)
def test_malformed_support_files_are_refused(tmp_path, panda_pair, fitted, edit, message):
    path = save_model(tmp_path / "c.npz", fitted.model_file)
    raw = _raw_file(path)
    edit(raw)
    raw["checksum"] = np.array(model_checksum(raw))
    bad = tmp_path / "bad.npz"
    with open(bad, "wb") as fh:
        np.savez(fh, **raw)
    with pytest.raises(ModelFormatError, match=message):
        load_model(bad, panda_pair)
    assert zipfile.is_zipfile(bad)


def _compiled_available() -> bool:
    from multiarm_sca.runtime import native as nat

    return nat.available() and hasattr(nat.module(), "ClearanceEvaluator")


@pytest.mark.skipif(not _compiled_available(), reason="the compiled evaluator is not built")
def test_compiled_evaluator_equals_the_numpy_path(panda_pair, fitted, data):
    Q, clr = data
    mf = fitted.model_file
    calibrated = type(mf)(**mf.__dict__)  # a non-identity map: its slope scales ∇d̂
    calibrated.weights = mf.weights.copy()
    calibrated.weights[:, -1] += 0.015
    calibrated.residual_bounds = mf.residual_bounds + 0.015
    calibrated.calibration_knots = calibration_knots(
        ClearanceModel(panda_pair, calibrated, native=False).clearance_batch(
            Q[200:], calibrated=False
        ),
        clr[200:],
        0.01,
    )[0]
    for model_file in (mf, calibrated):
        py = ClearanceModel(panda_pair, model_file, native=False)
        cc = ClearanceModel(panda_pair, model_file, native=True)
        assert cc.native and not py.native
        for q in Q[:120]:
            v0, g0 = py.clearance_and_grad(q)
            v1, g1 = cc.clearance_and_grad(q)
            assert v1 == pytest.approx(v0, abs=1e-12)
            np.testing.assert_allclose(g1, g0, atol=1e-10)
        np.testing.assert_allclose(
            cc.clearance_batch(Q[:60], calibrated=False),
            py.clearance_batch(Q[:60], calibrated=False),
            atol=1e-12,
        )


def test_numpy_path_when_the_compiled_one_is_off_or_cannot_serve(
    monkeypatch, panda_pair, fitted, data
):
    Q, _ = data
    monkeypatch.setenv("MULTIARM_SCA_NATIVE", "0")
    assert not ClearanceModel(panda_pair, fitted.model_file).native
    capsule = fit_clearance(
        panda_pair, Q[:100], ("left", "right"), cap=0.2, n_basis=2, geometry="capsule"
    )
    monkeypatch.delenv("MULTIARM_SCA_NATIVE")
    assert not ClearanceModel(panda_pair, capsule.model_file).native  # numpy serves capsules
    if _compiled_available():
        with pytest.raises(ValueError, match="needs the support geometry"):
            ClearanceModel(panda_pair, capsule.model_file, native=True)


def test_coincident_centres_start_from_a_fixed_direction():
    u, J = direction_jacobian(np.zeros(3), default_cones(), np.zeros(3, dtype=int))
    np.testing.assert_array_equal(u, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(J, 0.0)


def test_pair_rows_and_near_pair_sources(panda_pair, fitted, data):
    from multiarm_sca.runtime.clearance_rows import NearPairs

    Q, _ = data
    model = ClearanceModel(panda_pair, fitted.model_file, native=False)
    seen_two = 0
    for q in Q[200:260]:
        rows = model.pair_clearances(q, 0.02)
        v, g = model.clearance_and_grad(q)
        if v >= model.cap:
            assert rows == []
            continue
        assert rows[0][0] == pytest.approx(v, abs=1e-12)
        np.testing.assert_allclose(rows[0][1], g, atol=1e-12)
        vals = [r[0] for r in rows]
        assert vals == sorted(vals) and vals[-1] <= vals[0] + 0.02 + 1e-12
        seen_two += len(rows) > 1
        sources = NearPairs(model, n=3, window=0.02).sources()
        for k, src in enumerate(sources):
            d, gk = src.clearance_and_grad(q)
            if k < len(rows):
                assert d == rows[k][0]
                np.testing.assert_array_equal(gk, rows[k][1])
            else:
                assert d == model.cap and not gk.any()
    assert seen_two > 0
    with pytest.raises(ValueError, match="window"):
        model.pair_clearances(Q[0], -1.0)
    with pytest.raises(ValueError, match="positive integer"):
        NearPairs(model, n=0)


def test_envelope_gradient_keeps_the_value_and_drops_the_direction_term(panda_pair, fitted, data):
    Q, _ = data
    exact = ClearanceModel(panda_pair, fitted.model_file, native=False)
    env = ClearanceModel(panda_pair, fitted.model_file, envelope=True)
    assert not env.native
    differs = 0
    for q in Q[200:240]:
        v0, g0 = exact.clearance_and_grad(q)
        v1, g1 = env.clearance_and_grad(q)
        assert v1 == v0
        if v0 < exact.cap:
            differs += not np.allclose(g0, g1, atol=1e-9)
    assert differs > 0
    if _compiled_available():
        with pytest.raises(ValueError, match="exact gradient only"):
            ClearanceModel(panda_pair, fitted.model_file, native=True, envelope=True)


def test_learned_clearance_alone_in_a_controller_warns(panda_pair, fitted):
    """Learned clearance rows alone have let contacts happen in adversarial motions: the
    controller warns unless the exact near field is there too."""
    import warnings

    from multiarm_sca.runtime import NearField, SelfCollisionController
    from multiarm_sca.runtime.clearance_rows import NearPairs
    from multiarm_sca.runtime.controller import LearnedClearanceWarning

    model = ClearanceModel(panda_pair, fitted.model_file, native=False)
    with pytest.warns(LearnedClearanceWarning, match="near_field"):
        SelfCollisionController(panda_pair, [], clearance=[model])
    with pytest.warns(LearnedClearanceWarning):
        SelfCollisionController(panda_pair, [], clearance=NearPairs(model, n=2).sources())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SelfCollisionController(panda_pair, [], clearance=[model], near_field=NearField(panda_pair))
