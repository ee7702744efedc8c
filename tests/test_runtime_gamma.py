"""Γ evaluator: value against the format's formula, exact gradient against finite differences,
batch, pair-awareness, and every check of load_model."""

from __future__ import annotations

import numpy as np
import pytest

from _runtime_helpers import synthetic_model_file
from multiarm_sca.runtime import GammaModel, ModelFormatError, load_model, save_model
from multiarm_sca.scene import JointVectorError, load_scene


def reference_gamma(scene, mf, q):
    """Γ straight from MODEL_FORMAT (log-sum-exp so that it stays finite far from the data)."""
    x = (scene.features(q)[mf.feature_columns] - mf.feature_mean) / mf.feature_scale
    e = -mf.rbf_gamma * ((x - mf.support_vectors) ** 2).sum(axis=1)
    return 1.0 + float(np.sum(mf.coef * np.exp(e))) + mf.bias - mf.offset


def central_difference(f, q, h=1e-6):
    return np.array([(f(q + h * e) - f(q - h * e)) / (2 * h) for e in np.eye(len(q))])


def interior(scene, rng, n):
    span = scene.upper - scene.lower
    return rng.uniform(scene.lower + 1e-3 * span, scene.upper - 1e-3 * span, size=(n, len(span)))


@pytest.fixture(scope="module")
def pair_model(panda_pair):
    """A 300-SV model, evaluated in float64 (its default: exact)."""
    mf = synthetic_model_file(panda_pair, np.random.default_rng(1), n_sv=300)
    return mf, GammaModel.from_model_file(panda_pair, mf)


@pytest.fixture(scope="module")
def pair_model32(panda_pair, pair_model):
    """The same model with float32 as its default precision (what the controller asks for)."""
    mf, _ = pair_model
    return GammaModel.from_model_file(panda_pair, mf, precision="float32")


def test_value_matches_the_format_formula(panda_pair, pair_model, rng):
    mf, model = pair_model
    Q = interior(panda_pair, rng, 20)
    ref = np.array([reference_gamma(panda_pair, mf, q) for q in Q])
    np.testing.assert_allclose([model.gamma(q) for q in Q], ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.gamma_batch(Q), ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose([model.gamma_and_grad(q)[0] for q in Q], ref, rtol=0, atol=1e-12)
    assert ref.std() > 0.05  # a model that varies over the configurations


def test_gradient_matches_finite_differences(panda_pair, pair_model, pair_model32, rng):
    mf, model = pair_model
    assert model.precision == "float64" and pair_model32.precision == "float32"
    assert model._f32_ok  # standardised data: float32 is possible for this model
    for q in interior(panda_pair, rng, 5):
        fd = central_difference(lambda p: reference_gamma(panda_pair, mf, p), q)
        scale = max(1.0, np.abs(fd).max())
        _, grad = model.gamma_and_grad(q)
        assert np.linalg.norm(grad) > 1e-2
        np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-7 * scale)
        _, grad32 = pair_model32.gamma_and_grad(q)
        np.testing.assert_allclose(grad32, fd, rtol=0, atol=1e-4 * scale)


def test_float32_evaluation_is_within_its_bound_of_float64(panda_pair, pair_model, pair_model32):
    """float32: Γ within ~1e-6 of Σ|cᵢ|kᵢ (the size of the terms it sums), ∇Γ within 1e-4 of
    its largest component; batches stay float64; a precision that does not exist is refused."""
    mf, model = pair_model
    Q = interior(panda_pair, np.random.default_rng(11), 200)
    x = (panda_pair.features(Q)[:, mf.feature_columns] - mf.feature_mean) / mf.feature_scale
    sq = ((x[:, None, :] - mf.support_vectors[None]) ** 2).sum(axis=-1)
    terms = np.abs(mf.coef) * np.exp(-mf.rbf_gamma * sq)  # |cᵢ| kᵢ per configuration
    err, gerr = [], []
    for q in Q:
        v64, g64 = model.gamma_and_grad(q)
        v32, g32 = pair_model32.gamma_and_grad(q)
        assert pair_model32.gamma(q) == v32 == model.gamma(q, precision="float32")
        np.testing.assert_array_equal(model.gamma_and_grad(q, "float32")[1], g32)
        err.append(abs(v32 - v64))
        gerr.append(np.abs(g32 - g64).max() / np.abs(g64).max())
    assert np.all(np.array(err) <= 1e-6 * np.maximum(1.0, terms.sum(axis=1)))
    assert max(gerr) < 1e-4 and max(err) > 0  # (float32 does differ)
    np.testing.assert_array_equal(pair_model32.gamma_batch(Q[:5]), model.gamma_batch(Q[:5]))
    with pytest.raises(ValueError, match="precision must be one of"):
        GammaModel.from_model_file(panda_pair, mf, precision="float16")
    with pytest.raises(ValueError, match="precision must be one of"):
        model.gamma(Q[0], precision="half")


def test_float32_model_falls_back_to_float64_far_from_the_data(panda_pair, rng):
    """A query with γ‖x‖² beyond the float32 limit is evaluated in float64 (exactly the float64
    model's result), so float32 exp never overflows."""
    mf = synthetic_model_file(panda_pair, rng, n_sv=50)
    mf.feature_scale = np.full(mf.n_features, 0.02)  # standardised queries far from the SVs
    m32 = GammaModel.from_model_file(panda_pair, mf, precision="float32")
    m64 = GammaModel.from_model_file(panda_pair, mf)
    assert m32._f32_ok  # the support vectors themselves are within range
    q = interior(panda_pair, rng, 1)[0]
    x = (panda_pair.features(q)[mf.feature_columns] - mf.feature_mean) / mf.feature_scale
    assert mf.rbf_gamma * float(x @ x) > m32._f32_gx2_max
    v32, g32 = m32.gamma_and_grad(q)
    v64, g64 = m64.gamma_and_grad(q)
    assert v32 == v64 and np.isfinite(v32)
    np.testing.assert_array_equal(g32, g64)


def test_gradient_from_shared_features_equals_the_direct_call(
    panda_pair, pair_model, pair_model32, rng
):
    for model in (pair_model[1], pair_model32):
        _shared_features_call(panda_pair, model, rng)


def _shared_features_call(panda_pair, model, rng):
    kin = panda_pair.kinematics()
    q = interior(panda_pair, rng, 1)[0]
    kin.update(q, jacobians=True)
    phi, jac = kin.features(), kin.feature_jacobian()
    out = np.full(panda_pair.n_active, np.nan)
    value, grad = model.gamma_and_grad_from_features(phi, jac, out=out)
    assert grad is out
    v2, g2 = model.gamma_and_grad(q)
    assert value == pytest.approx(v2, abs=1e-14)
    np.testing.assert_allclose(out, g2, atol=1e-14)


def test_zero_coefficients_and_far_configurations(panda_pair, rng):
    """Zero coefficients are dropped; tiny feature scales (γ‖x‖² ≫ 700) stay finite and exact."""
    mf = synthetic_model_file(panda_pair, rng, n_sv=40)
    mf.coef[::2] = 0.0
    model = GammaModel.from_model_file(panda_pair, mf)
    assert model.n_support == 20
    q = interior(panda_pair, rng, 1)[0]
    assert model.gamma(q) == pytest.approx(reference_gamma(panda_pair, mf, q), abs=1e-12)
    # an SV at the scaled features of q with a tiny scale: ‖x‖² ~ 1e6 but ‖x − sv‖ = 0
    scale = np.full(mf.n_features, 1e-3)
    x = (panda_pair.features(q) - mf.feature_mean) / scale
    far = GammaModel.from_arrays(
        panda_pair, x[None], np.array([-2.0]), 0.5, bias=1.0,
        feature_mean=mf.feature_mean, feature_scale=scale,
    )  # fmt: skip
    assert not far._f32_ok  # γ‖xᵢ‖² ≫ F32_GX2_MAX: float64 even where float32 is asked for
    assert far.gamma(q, precision="float32") == far.gamma(q)
    value, grad = far.gamma_and_grad(q)
    # the expansion ‖x‖² − 2x·xᵢ + ‖xᵢ‖² loses ~eps·γ‖x‖² ≈ 1e-10 relative here
    assert value == pytest.approx(0.0, abs=1e-8) and np.all(np.isfinite(grad))
    np.testing.assert_allclose(grad, 0.0, atol=1e-6)  # at the centre of the kernel


def test_pair_model_in_a_three_arm_scene_reads_only_its_arms():
    trio = load_scene("panda-trio")
    rng = np.random.default_rng(3)
    arms = (trio.arms[0].name, trio.arms[2].name)
    mf = synthetic_model_file(trio, rng, n_sv=100, arms=arms)
    model = GammaModel.from_model_file(trio, mf)
    assert model.pair == (0, 2)
    q = interior(trio, rng, 1)[0]
    value, grad = model.gamma_and_grad(q)
    middle = trio.arms[1].index
    np.testing.assert_array_equal(grad[middle], 0.0)
    q2 = q.copy()
    q2[middle] = trio.home[middle]
    assert model.gamma(q2) == pytest.approx(value, abs=1e-14)  # other arm does not matter
    fd = central_difference(lambda p: reference_gamma(trio, mf, p), q)
    np.testing.assert_allclose(grad, fd, atol=1e-7 * max(1.0, np.abs(fd).max()))


def test_file_round_trip(tmp_path, panda_pair, pair_model, rng):
    mf, model = pair_model
    loaded = load_model(save_model(tmp_path / "m.npz", mf), panda_pair)
    Q = interior(panda_pair, rng, 5)
    np.testing.assert_array_equal(loaded.gamma_batch(Q), model.gamma_batch(Q))
    assert loaded.path == tmp_path / "m.npz" and loaded.arms == ("left", "right")


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"scene_fingerprint": "1a2b" * 16}, r"scene fingerprint 1a2b1a2b… does not match scene"),
        ({"metadata": {}}, r"metadata has no 'feature_spec'"),
        ({"metadata": {"feature_spec": {"frames": [["a"], ["b"]]}}}, r"feature_spec frames"),
    ],
)
def test_load_model_checks_the_scene(tmp_path, panda_pair, rng, override, message):
    mf = synthetic_model_file(panda_pair, rng, n_sv=10, **override)
    path = save_model(tmp_path / "m.npz", mf)
    with pytest.raises(ModelFormatError, match=f"^model file m.npz: {message}"):
        load_model(path, panda_pair)


def test_load_model_checks_arms_and_feature_columns(tmp_path, panda_pair, rng):
    mf = synthetic_model_file(panda_pair, rng, n_sv=10)
    mf.arms = ("left", "middle")
    with pytest.raises(ModelFormatError, match="arm 'middle' is not in scene 'panda-pair'"):
        load_model(save_model(tmp_path / "m.npz", mf), panda_pair)
    mf.arms = ("left", "right")
    mf.feature_columns = mf.feature_columns[::-1].copy()
    with pytest.raises(ModelFormatError, match="feature columns do not match"):
        load_model(save_model(tmp_path / "m.npz", mf), panda_pair)


def test_joint_vectors_are_checked(panda_pair, pair_model):
    _, model = pair_model
    bad = panda_pair.home.copy()
    bad[3] = np.nan
    for call in (model.gamma, model.gamma_and_grad):
        with pytest.raises(JointVectorError, match="not finite"):
            call(bad)
    far = panda_pair.home.copy()
    far[0] = panda_pair.upper[0] + 0.1
    with pytest.raises(JointVectorError, match="outside the joint limits"):
        model.gamma_batch(far[None])
    with pytest.raises(JointVectorError, match="shape"):
        model.gamma(far[:5])


def test_distance_input_pair_model_in_a_three_arm_scene():
    """ψ with the inter-arm distances of arms (b, c) of panda-trio: Γ from q equals the
    closed form on [φ_c, ‖p_i − p_j‖], ∇Γ matches finite differences and is zero on arm a."""
    from multiarm_sca.scene.distances import with_distances

    trio = load_scene("panda-trio")
    arms = (trio.arms[1].name, trio.arms[2].name)
    cols, pairs = trio.feature_columns(list(arms)), trio.distance_pairs(list(arms))
    rng = np.random.default_rng(8)
    Q = rng.uniform(trio.lower, trio.upper, (300, trio.n_active))
    X = with_distances(trio.features(Q)[:, cols], pairs)
    mu, sd = X.mean(axis=0), X.std(axis=0) + 1e-3  # (link 0's centre does not move)
    coef, gamma = rng.normal(size=150) * 0.3, 1.0 / X.shape[1]
    sv = (X[:150] - mu) / sd
    model = GammaModel.from_arrays(
        trio, sv, coef, gamma, bias=0.5, feature_mean=mu, feature_scale=sd, arms=arms,
        distances=True,
    )  # fmt: skip
    assert model.n_features == 60 + 100 and model.pair == (1, 2)
    q = Q[200]
    x = (with_distances(trio.features(q)[None, cols], pairs)[0] - mu) / sd
    expected = 1.0 + coef @ np.exp(-gamma * ((sv - x) ** 2).sum(axis=1)) + 0.5
    value, grad = model.gamma_and_grad(q)
    assert value == pytest.approx(expected, abs=1e-12)
    assert model.gamma_batch(Q[200:201])[0] == pytest.approx(expected, abs=1e-12)
    np.testing.assert_array_equal(grad[trio.arms[0].index], 0.0)
    fd = central_difference(model.gamma, q)
    np.testing.assert_allclose(grad, fd, atol=1e-5 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize("native", [False, True])
def test_proximity_input_model(tmp_path, native):
    """ψ = exp(−d/λ) of the inter-arm key-point distances (no coordinates): Γ from q equals the
    closed form, in the batch too; ∇Γ matches finite differences in float64 and float32 and is
    zero on the third arm; the file keeps λ (numpy and compiled evaluators)."""
    from multiarm_sca.runtime import native as native_mod
    from multiarm_sca.scene.distances import point_distances

    if native and not native_mod.available():
        pytest.skip("the compiled evaluator is not built")
    trio = load_scene("panda-trio")
    arms = (trio.arms[0].name, trio.arms[2].name)
    cols, pairs = trio.feature_columns(list(arms)), trio.distance_pairs(list(arms))
    rng = np.random.default_rng(9)
    Q = interior(trio, rng, 300)
    length = 0.15
    X = np.exp(-point_distances(trio.features(Q)[:, cols], pairs) / length)
    mu, sd = X.mean(axis=0), X.std(axis=0) + 1e-3
    coef, gamma = rng.normal(size=150) * 0.3, 1.0 / X.shape[1]
    sv = (X[:150] - mu) / sd
    built = GammaModel.from_arrays(
        trio, sv, coef, gamma, bias=0.2, feature_mean=mu, feature_scale=sd, arms=arms,
        proximity_length=length,
    )  # fmt: skip
    loaded = load_model(save_model(tmp_path / "p.npz", built.model_file), trio)
    model = GammaModel(trio, loaded.model_file, native=native)
    assert model.model_file.proximity_length == length and model.model_file.format_version == 4
    assert model.n_features == len(pairs) == 100 and model.input.head == 0
    assert (model._native is not None) == native
    for q in Q[200:204]:
        x = (np.exp(-point_distances(trio.features(q)[None, cols], pairs)[0] / length) - mu) / sd
        expected = 1.0 + coef @ np.exp(-gamma * ((sv - x) ** 2).sum(axis=1)) + 0.2
        value, grad = model.gamma_and_grad(q)
        assert value == pytest.approx(expected, abs=1e-12)
        assert model.gamma(q) == pytest.approx(expected, abs=1e-12)
        np.testing.assert_array_equal(grad[trio.arms[1].index], 0.0)
        fd = central_difference(model.gamma, q)
        scale = max(1.0, np.abs(fd).max())
        np.testing.assert_allclose(grad, fd, atol=1e-6 * scale)
        _, grad32 = model.gamma_and_grad(q, precision="float32")
        np.testing.assert_allclose(grad32, fd, atol=1e-4 * scale)
    ref = np.array([model.gamma(q) for q in Q[:20]])
    np.testing.assert_allclose(model.gamma_batch(Q[:20]), ref, atol=1e-12)
    twin = model.copy()  # its own ψ map keeps λ
    assert twin.gamma(Q[5]) == model.gamma(Q[5])


def test_proximity_model_files_are_checked(tmp_path, panda_pair, rng):
    """A negative λ, a proximity model whose features are not its pairs, and λ in a version-3
    file are refused with one line naming the problem."""
    import dataclasses

    from multiarm_sca.runtime.model_file import model_checksum, read_model_file, to_arrays

    mf = synthetic_model_file(panda_pair, rng, n_sv=10)
    with pytest.raises(ModelFormatError, match="'proximity_length': proximity length must be"):
        save_model(tmp_path / "m.npz", dataclasses.replace(mf, proximity_length=-0.1))
    with pytest.raises(ModelFormatError, match="needs distance pairs"):
        save_model(tmp_path / "m.npz", dataclasses.replace(mf, proximity_length=0.1))
    arrays = to_arrays(mf)
    arrays["format_version"] = np.array(3, dtype=np.int64)
    arrays["checksum"] = np.array(model_checksum(arrays))
    with open(tmp_path / "v3.npz", "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(ModelFormatError, match=r"unexpected key\(s\) proximity_length"):
        read_model_file(tmp_path / "v3.npz")
