import numpy as np
import pytest

from multiarm_sca.scene import JointVectorError, SceneError, builtin_scenes, load_scene


def test_builtins_listed():
    assert {"panda-pair", "baxter", "panda-trio"} <= set(builtin_scenes())


def test_panda_pair_matches_design(panda_pair):
    s = panda_pair
    assert s.n_active == 14
    assert [a.name for a in s.arms] == ["left", "right"]
    assert s.joint_names[:7] == [f"left/panda_joint{i}" for i in range(1, 8)]
    assert s.joint_names[7:] == [f"right/panda_joint{i}" for i in range(1, 8)]
    np.testing.assert_allclose(
        s.lower[:7], [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
    )
    np.testing.assert_allclose(
        s.upper[7:], [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
    )
    # every (left geometry, right geometry) pair, link0, hand and fingers included: 17 x 17
    assert len(s.collision_pairs) == 17 * 17
    names = {s.geom_model.geometryObjects[i].name.split("/")[0] for i, _ in s.collision_pairs}
    assert names == {"left"}
    assert s.n_features == 36
    # right arm base at (1, 0, 0) rotated pi about z: at q = 0 its joint-3 origin mirrors the left's
    q = np.clip(np.zeros(14), s.lower, s.upper)
    phi = s.features(q).reshape(12, 3)
    np.testing.assert_allclose(phi[6] - [1.0, 0, 0], phi[0] * [-1, -1, 1], atol=1e-9)
    assert all(f.endswith("panda_hand_tcp") for f in (s.arms[0].task_frame, s.arms[1].task_frame))


@pytest.mark.parametrize("name", ["panda-pair", "baxter", "panda-trio"])
def test_feature_jacobian_matches_finite_differences(name):
    s = load_scene(name)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(s.lower + 1e-3, s.upper - 1e-3)
        jac = s.feature_jacobian(q)
        eps = 1e-6
        fd = np.empty_like(jac)
        for k in range(s.n_active):
            dq = np.zeros(s.n_active)
            dq[k] = eps
            fd[:, k] = (s.features(q + dq) - s.features(q - dq)) / (2 * eps)
        np.testing.assert_allclose(jac, fd, atol=1e-7)


@pytest.mark.parametrize("name", ["panda-pair", "baxter", "panda-trio"])
def test_task_jacobian_matches_pinocchio(name):
    import pinocchio as pin

    s = load_scene(name)
    q = np.random.default_rng(0).uniform(s.lower, s.upper)
    kin = s.kinematics()
    kin.update(q, jacobians=True)
    pos, jac = kin.task_positions(), kin.task_jacobians(twist=True)
    m, d = s.model, s.model.createData()
    pin.computeJointJacobians(m, d, s.to_pinocchio(q))
    pin.updateFramePlacements(m, d)
    for a, fid in enumerate(s.key_points.task_frame_ids.tolist()):
        np.testing.assert_allclose(pos[a], d.oMf[fid].translation, atol=1e-12)
        ref = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(jac[a][:, s.order.inverse], ref, atol=1e-12)


@pytest.mark.parametrize("name", ["panda-pair", "baxter"])
def test_strided_frame_reads_equal_one_by_one_reads(name):
    """The one-view read of the frame placements gives what one call per frame gives (the
    fallback path), for φ, ∂φ/∂q and the task frames, over several configurations."""
    s = load_scene(name)
    fast, slow = s.kinematics(), s.kinematics()
    assert fast._translations is not None  # Pinocchio's layout is the strided one here
    slow._translations = None
    rng = np.random.default_rng(3)
    for q in rng.uniform(s.lower, s.upper, (5, s.n_active)):
        for kin in (fast, slow):
            kin.update(q, jacobians=True)
        np.testing.assert_array_equal(fast.features(), slow.features())
        np.testing.assert_array_equal(fast.feature_jacobian(), slow.feature_jacobian())
        np.testing.assert_array_equal(fast.task_positions(), slow.task_positions())
        np.testing.assert_array_equal(fast.task_jacobians(True), slow.task_jacobians(True))
        phi = fast.features().copy()
        for kin in (fast, slow):
            kin.update(q)  # positions only
        np.testing.assert_array_equal(fast.features(), slow.features())
        np.testing.assert_array_equal(fast.features(), phi)


def test_features_batched_equals_single(panda_pair):
    s = panda_pair
    Q = np.random.default_rng(1).uniform(s.lower, s.upper, (20, 14))
    F = s.features(Q)
    assert F.shape == (20, 36)
    for n in range(20):
        np.testing.assert_array_equal(F[n], s.features(Q[n]))


def test_feature_columns(panda_pair):
    np.testing.assert_array_equal(panda_pair.feature_columns(["right"]), np.arange(18, 36))
    np.testing.assert_array_equal(panda_pair.feature_columns(["left", "right"]), np.arange(36))
    with pytest.raises(SceneError, match="no arm 'middle'"):
        panda_pair.feature_columns(["middle"])


def test_baxter_arms_are_joint_subsets_of_one_urdf():
    s = load_scene("baxter")
    assert {a.robot for a in s.arms} == {"baxter"}
    assert s.n_active == 14
    # the torso belongs to neither arm, so no pair involves it
    owners = s.geometry_owner
    assert (owners == -1).any()
    for i, j in s.collision_pairs:
        assert {owners[i], owners[j]} == {0, 1}


def test_trio_has_three_arm_pairs():
    s = load_scene("panda-trio")
    assert s.arm_pairs == [(0, 1), (0, 2), (1, 2)]
    assert all(len(v) == 289 for v in s.pair_collision_indices.values())
    assert s.n_features == 90  # 10 key points per arm: joint origins and link centres


def test_fingerprint_depends_on_placement(tmp_path):
    from importlib import resources

    src = (resources.files("multiarm_sca.scene") / "scenes" / "panda-pair.toml").read_text()
    a = tmp_path / "a.toml"
    a.write_text(src)
    b = tmp_path / "b.toml"
    b.write_text(src.replace("xyz = [1.0, 0.0, 0.0]", "xyz = [1.1, 0.0, 0.0]"))
    fa, fb = load_scene(a).fingerprint, load_scene(b).fingerprint
    assert fa == load_scene("panda-pair").fingerprint
    assert fa != fb


def test_check_q_rejects_bad_vectors(panda_pair):
    s = panda_pair
    q = s.home.copy()
    s.check_q(q)
    with pytest.raises(JointVectorError, match="shape"):
        s.check_q(q[:5])
    bad = q.copy()
    bad[3] = np.nan
    with pytest.raises(JointVectorError, match="not finite: left/panda_joint4"):
        s.check_q(bad)
    bad = q.copy()
    bad[10] = 5.0
    with pytest.raises(JointVectorError, match="outside the joint limits: right/panda_joint4"):
        s.check_q(bad)


def test_scene_errors(tmp_path):
    with pytest.raises(SceneError, match="unknown scene"):
        load_scene("no-such-scene")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(SceneError, match="invalid TOML"):
        load_scene(bad)
    missing = tmp_path / "missing.toml"
    missing.write_text(
        'name = "m"\n[[robots]]\nname = "a"\nurdf = "nowhere.urdf"\n'
        '[[arms]]\nname = "l"\nrobot = "a"\njoints = ["j"]\ntask_frame = "t"\n'
        '[[arms]]\nname = "r"\nrobot = "a"\njoints = ["k"]\ntask_frame = "t"\n'
    )
    with pytest.raises(SceneError, match="URDF not found"):
        load_scene(missing)


def test_missing_mesh_is_named(tmp_path):
    from importlib import resources

    from multiarm_sca.scene.paths import example_robot_data_share

    urdf = (
        example_robot_data_share() / "example-robot-data/robots/panda_description/urdf/panda.urdf"
    )
    text = urdf.read_text().replace("collision/link3.stl", "collision/link3_missing.stl")
    local = tmp_path / "panda.urdf"
    local.write_text(text)
    src = (resources.files("multiarm_sca.scene") / "scenes" / "panda-pair.toml").read_text()
    scene = tmp_path / "s.toml"
    scene.write_text(src.replace('"erd:panda_description/urdf/panda.urdf"', f'"{local}"', 1))
    with pytest.raises(SceneError, match=r"mesh not found: .*link3_missing\.stl"):
        load_scene(scene)


def test_cli_scene_show(capsys):
    from multiarm_sca.cli import main

    assert main(["scene", "show", "panda-pair"]) == 0
    out = capsys.readouterr().out
    assert "fingerprint" in out and "289 collision pairs" in out
    assert main(["scene", "show", "nope"]) == 1
    assert "unknown scene 'nope'" in capsys.readouterr().err


def test_scene_and_kinematics_survive_pickling(panda_pair):
    import pickle

    s = panda_pair
    s.features(s.home)  # populate the cached evaluator first
    s2 = pickle.loads(pickle.dumps(s))
    assert s2.fingerprint == s.fingerprint
    Q = np.random.default_rng(0).uniform(s.lower, s.upper, (5, s.n_active))
    np.testing.assert_array_equal(s2.features(Q), s.features(Q))
    kin = pickle.loads(pickle.dumps(s.kinematics()))
    kin.update(Q[1], jacobians=True)
    phi, jac = kin.features(), kin.feature_jacobian()
    np.testing.assert_array_equal(phi, s.features(Q[1]))
    np.testing.assert_allclose(jac, s.feature_jacobian(Q[1]), atol=1e-12)


def test_inter_arm_distances_and_their_pullback(panda_pair):
    """ψ's distances equal the pairwise norms, and the pullback is the transposed Jacobian
    (finite differences on φ_c)."""
    from multiarm_sca.scene.distances import (
        DistanceMap,
        check_pairs,
        inter_arm_pairs,
        point_distances,
        with_distances,
    )

    s = panda_pair
    pairs = s.distance_pairs(["right", "left"])  # order of the names does not matter
    np.testing.assert_array_equal(pairs, inter_arm_pairs(6, 6))
    assert pairs[:3].tolist() == [[0, 6], [0, 7], [0, 8]] and len(pairs) == 36
    assert check_pairs(pairs, 12) is None and "outside" in check_pairs(pairs, 11)
    with pytest.raises(SceneError, match="two different arms"):
        s.distance_pairs(["left", "left"])
    rng = np.random.default_rng(5)
    Q = rng.uniform(s.lower, s.upper, (4, s.n_active))
    F = s.features(Q)
    P = F.reshape(4, 12, 3)
    ref = np.linalg.norm(P[:, pairs[:, 0]] - P[:, pairs[:, 1]], axis=-1)
    np.testing.assert_allclose(point_distances(F, pairs), ref, atol=1e-15)
    psi = with_distances(F.astype(np.float32), pairs)
    assert psi.dtype == np.float32 and psi.shape == (4, 72)
    np.testing.assert_allclose(psi[:, 36:], ref, atol=1e-6)
    dm = DistanceMap(pairs, 36)
    d = np.empty(36)
    phi = F[0]
    dm.values(phi, d)
    np.testing.assert_allclose(d, ref[0], atol=1e-15)
    g_d = rng.normal(size=36)
    g = dm.pullback(g_d, np.zeros(36))
    eps = 1e-7
    fd = np.empty(36)
    for k in range(36):
        e = np.zeros(36)
        e[k] = eps
        fd[k] = (
            g_d
            @ (point_distances((phi + e)[None], pairs) - point_distances((phi - e)[None], pairs))[0]
            / (2 * eps)
        )
    np.testing.assert_allclose(g, fd, atol=1e-6)


def test_proximity_input_and_its_pullback(panda_pair):
    """A proximity ψ is exp(−d/λ) of the inter-arm distances alone, one vector at a time as in
    the batch; its pullback is the transposed Jacobian (finite differences on φ_c); an empty
    pair list or a bad λ is refused."""
    from multiarm_sca.scene.distances import check_proximity_length, point_distances
    from multiarm_sca.scene.inputs import ModelInput

    s = panda_pair
    psi = ModelInput.for_arms(s, ["left", "right"], distances=False, proximity_length=0.1)
    assert psi.n_features == 36 and psi.head == 0 and len(psi.distance_pairs) == 36
    rng = np.random.default_rng(6)
    Q = rng.uniform(s.lower, s.upper, (3, s.n_active))
    F = s.features(Q)
    ref = np.exp(-point_distances(F[:, psi.columns], psi.distance_pairs) / 0.1)
    np.testing.assert_allclose(psi.batch(F), ref, rtol=1e-14, atol=0)
    assert psi.batch(F.astype(np.float32)).dtype == np.float32
    phi = F[1]
    np.testing.assert_allclose(psi.value(phi), ref[1], rtol=1e-14, atol=0)
    g_psi = rng.normal(size=36)
    psi.grad[:] = g_psi
    g = psi.pullback().copy()
    fd = np.empty(36)
    for k in range(36):
        e = np.zeros(s.n_features)
        e[psi.columns[k]] = 1e-7
        fd[k] = g_psi @ (psi.batch((phi + e)[None])[0] - psi.batch((phi - e)[None])[0]) / 2e-7
    np.testing.assert_allclose(g, fd, atol=1e-6 * np.abs(fd).max())
    psi.value(phi)  # the pullback starts from zero each time (no coordinates in ψ)
    psi.grad[:] = g_psi
    np.testing.assert_array_equal(psi.pullback(), g)
    with pytest.raises(ValueError, match="needs at least one distance pair"):
        ModelInput(psi.columns, np.zeros((0, 2), np.int64), s.n_features, 0.1)
    assert check_proximity_length(0.0) is None and check_proximity_length(0.05) is None
    assert "≥ 0" in check_proximity_length(-1.0) and "≥ 0" in check_proximity_length(np.nan)
