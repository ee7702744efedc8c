"""Key points that see all of an arm's geometry (``scene.keycover``): the link centres
``scene init`` adds for bodies far from every joint origin and for joints that move no key
point."""

from pathlib import Path

import numpy as np
import pytest

from multiarm_sca.scene import load_scene
from multiarm_sca.scene.init import init_scene
from multiarm_sca.scene.keycover import COVER_RADIUS, covering_frames
from multiarm_sca.scene.paths import resolve_path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "scenes"


def _unseen_joints(scene) -> list[str]:
    """Active joints whose column of ∂φ/∂q is zero at a few random configurations."""
    rng = np.random.default_rng(3)
    moved = np.zeros(scene.n_active)
    for _ in range(3):
        J = scene.feature_jacobian(rng.uniform(scene.lower, scene.upper))
        moved = np.maximum(moved, np.abs(J).max(axis=0))
    return [scene.joint_names[k] for k in np.flatnonzero(moved < 1e-9)]


@pytest.fixture(scope="module")
def baxter_init(tmp_path_factory):
    urdf = resolve_path("erd:baxter_description/urdf/baxter.urdf", None)
    path = tmp_path_factory.mktemp("init") / "baxter-arms.toml"
    path.write_text(init_scene([urdf], "baxter-arms"))
    return path


def test_joint_origins_alone_miss_geometry_and_the_wrist_roll():
    scene = load_scene("baxter")  # automatic joint-origin key points
    assert sorted(_unseen_joints(scene)) == ["left/left_w2", "right/right_w2"]
    extra = covering_frames(scene, scene.arm_index("right"))
    # the shoulder column is 0.24 m from every joint origin; w2 turns the fingers only
    assert extra[0] == "baxter/right_upper_shoulder@centre"
    assert any("finger" in f for f in extra[1:])


def test_scene_init_writes_covering_key_points(baxter_init):
    scene = load_scene(baxter_init)
    text = baxter_init.read_text()
    assert '"right_upper_shoulder@centre"' in text and '"left_upper_shoulder@centre"' in text
    assert _unseen_joints(scene) == []  # every joint moves a key point
    for a in range(len(scene.arms)):
        assert covering_frames(scene, a) == ()  # nothing left to cover
    # the example scene is this file
    shipped = load_scene(EXAMPLES / "baxter-arms.toml")
    assert shipped.feature_spec() == scene.feature_spec()


def test_every_body_is_near_a_key_point(baxter_init):
    import pinocchio as pin

    from multiarm_sca.scene.keycover import _link_centres

    scene = load_scene(baxter_init)
    data = scene.model.createData()
    rng = np.random.default_rng(5)
    for a in range(len(scene.arms)):
        _, joints, local = _link_centres(scene, a)
        fids = scene.key_points.frame_ids[scene.key_points.arm == a]
        for _ in range(4):
            q = rng.uniform(scene.lower, scene.upper)
            pin.framesForwardKinematics(scene.model, data, scene.to_pinocchio(q[None])[0])
            P = np.array([data.oMf[int(f)].translation for f in fids])
            C = np.array([data.oMi[int(j)].act(c) for j, c in zip(joints, local, strict=True)])
            gaps = np.linalg.norm(C[:, None] - P[None], axis=2).min(axis=1)
            assert gaps.max() <= COVER_RADIUS + 0.02


def test_small_lever_adds_nothing():
    # the Z1's gripper turns with joint 6 about an axis 3 mm from its centre: not worth a point
    scene = load_scene(EXAMPLES / "z1-pair.toml")
    assert covering_frames(scene, 0) == ()
    assert len(_unseen_joints(scene)) == 2
