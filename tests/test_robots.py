"""Scenes of any URDF arms: the example scenes of example-robot-data build and label like
python-fcl and a plain ``pin.computeCollisions`` loop; the built-ins keep their fingerprints;
reach spheres bound the arms and skip pairs that cannot touch."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from multiarm_sca.sampling import BalancedSampler, CollisionLabeller, FclLabeller, make_chunk
from multiarm_sca.scene import load_scene
from multiarm_sca.scene.reach import reach_spheres, reachable_pairs

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "scenes"
SCENES = sorted(p.name for p in EXAMPLES.glob("*.toml"))

#: fingerprints of the built-in scenes: datasets and model files made for them depend on these
BUILTIN_FINGERPRINTS = {
    "panda-pair": "d322bc4b8b89774f42ee8df4c71d3db1d0cd24a70c829674716b0e9b5e66d70a",
    "baxter": "0e9a479aa0f10023cfa287f34c74a362f24350bcdb583bfa5a63bda27d998489",
    "panda-trio": "6162f8973a5a580ebc16c9ab88fb014e088455e6721bd4674542ec5e728aeb06",
}


@pytest.mark.parametrize("name", sorted(BUILTIN_FINGERPRINTS))
def test_builtin_fingerprints_unchanged(name):
    assert load_scene(name).fingerprint == BUILTIN_FINGERPRINTS[name]


def test_there_are_the_example_scenes():
    assert {"ur5-pair.toml", "panda-ur5.toml", "xarm7-kinova.toml", "z1-pair.toml"} <= set(SCENES)
    assert "baxter-arms.toml" in SCENES and "mixed-trio.toml" in SCENES


def _loop(scene, Q):
    data, gd = scene.model.createData(), scene.geom_model.createData()
    gm = scene.geom_model
    return np.array([pin.computeCollisions(scene.model, data, gm, gd, q, True) for q in Q])


@pytest.mark.parametrize("name", SCENES)
def test_example_scene_labels_agree(name):
    scene = load_scene(EXAMPLES / name)
    assert len(scene.arms) >= 2 and len(scene.collision_pairs) > 0
    _, q, label, _, _ = make_chunk(scene, BalancedSampler(ratio=0.5), 7, 0, 40, n_threads=2)
    Q = q.astype(float)
    assert (label == -1).sum() == 20  # both classes are covered
    collided = _loop(scene, scene.to_pinocchio(Q))
    np.testing.assert_array_equal(np.where(collided, -1, 1), label)
    np.testing.assert_array_equal(CollisionLabeller(scene).label(Q), label)
    assert (FclLabeller(scene).label(Q) == label).mean() >= 0.95


def test_ur_world_joint_does_not_collide():
    # every UR URDF of example-robot-data has its own 'world_joint' from a 'world' root link
    scene = load_scene(EXAMPLES / "ur5-pair.toml")
    names = list(scene.model.names)
    assert len(set(names)) == len(names)
    assert "left/world_joint" in scene.urdf_xml and "left/world_joint_1" in scene.urdf_xml


def test_mixed_joint_counts():
    scene = load_scene(EXAMPLES / "panda-ur5.toml")
    assert [len(a.joints) for a in scene.arms] == [7, 6]
    assert scene.n_active == 13


def test_reach_spheres_bound_the_geometry():
    scene = load_scene(EXAMPLES / "mixed-trio.toml")
    spheres = reach_spheres(scene)
    rng = np.random.default_rng(3)
    data, gd = scene.model.createData(), scene.geom_model.createData()
    for q in rng.uniform(scene.lower, scene.upper, size=(200, scene.n_active)):
        pin.updateGeometryPlacements(scene.model, data, scene.geom_model, gd, scene.to_pinocchio(q))
        for g, placement in enumerate(gd.oMg):
            a = scene.geometry_owner[g]
            if a >= 0:
                dist = np.linalg.norm(placement.translation - spheres[a].centre)
                assert dist <= spheres[a].radius
    # panda at x=0 and xarm7 at x=2.2 cannot touch; the other two pairs can
    assert reachable_pairs(scene) == [(0, 1), (1, 2)]
    assert reachable_pairs(load_scene("panda-trio")) == [(0, 1), (0, 2), (1, 2)]


def test_unreachable_pair_never_collides():
    scene = load_scene(EXAMPLES / "mixed-trio.toml")
    idx = scene.pair_collision_indices[(0, 2)]
    pairs = [scene.collision_pairs[k] for k in idx]
    gm = scene.geom_model.copy()
    gm.removeAllCollisionPairs()
    for gi, gj in pairs:
        gm.addCollisionPair(pin.CollisionPair(gi, gj))
    rng = np.random.default_rng(5)
    Q = scene.to_pinocchio(rng.uniform(scene.lower, scene.upper, size=(300, scene.n_active)))
    data, gd = scene.model.createData(), gm.createData()
    assert not any(pin.computeCollisions(scene.model, data, gm, gd, q, False) for q in Q)


def test_link_centre_key_points(tmp_path):
    src = (EXAMPLES / "xarm7-kinova.toml").read_text()
    text = src.replace(
        'feature_frames = ["joint3", "joint4", "joint6", "link_eef", "link_base@centre", '
        '"link2@centre", "link7@centre"]',
        'feature_frames = ["link3@centre", "joint4", "link_eef"]',
    )
    assert text != src
    path = tmp_path / "centres.toml"
    path.write_text(text)
    base = load_scene(EXAMPLES / "xarm7-kinova.toml")
    scene = load_scene(path)
    assert scene.fingerprint == base.fingerprint  # same robots, other key points
    assert scene.arms[0].feature_frames[0] == "xarm7/link3@centre"
    # the point is the centre of link3's collision box: it moves with joint 3 and lies inside
    # the box of the link's geometry, away from both joint origins
    fid = int(scene.key_points.frame_ids[0])
    frame = scene.model.frames[fid]
    geoms = [
        g
        for g in scene.geom_model.geometryObjects
        if scene.model.frames[g.parentFrame].name == "xarm7/link3"
    ]
    assert frame.parentJoint == geoms[0].parentJoint
    assert np.linalg.norm(frame.placement.translation) > 0.01
    phi = scene.features(scene.home)
    assert np.all(np.isfinite(phi)) and phi.shape == (scene.n_features,)
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("link3@centre", "nolink@centre"))
    with pytest.raises(Exception, match=r"key point 'nolink@centre' needs link 'nolink'"):
        load_scene(bad)


def test_ur5_pair_is_scene_init_with_placed_bases(tmp_path):
    from multiarm_sca.scene.init import init_scene
    from multiarm_sca.scene.paths import resolve_path

    ur5 = resolve_path("erd:ur_description/urdf/ur5_robot.urdf", None)
    text = init_scene([ur5, ur5], "ur5-pair")
    # the edits: robot and arm names, the second base 1 m away facing the first
    text = text.replace('"ur5-2"', '"right"').replace('"ur5"', '"left"')
    text = text.replace(
        "xyz = [1.0, 0.0, 0.0]   # [m] place the base\nrpy = [0.0, 0.0, 0.0]",
        "xyz = [1.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 3.141592653589793]",
    )
    path = tmp_path / "ur5-pair.toml"
    path.write_text(text)
    edited, shipped = load_scene(path), load_scene(EXAMPLES / "ur5-pair.toml")
    assert edited.fingerprint == shipped.fingerprint
    assert edited.feature_spec() == shipped.feature_spec()
