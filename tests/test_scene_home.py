"""Every built-in and example scene has a home configuration that is collision-free with at
least 2 cm between the arms (exact mesh distance of every checked pair), with each hand in
front of its robot's base; a scene file's ``home`` is validated and stays out of the
fingerprint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.scene import builtin_scenes, load_scene
from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.scene import Scene
from multiarm_sca.scene.spec import read_scene_file

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "scenes"
SCENES = sorted(builtin_scenes()) + sorted(str(p) for p in EXAMPLES.glob("*.toml"))
#: least exact distance [m] between the arms at home
HOME_CLEARANCE = 0.02


@pytest.mark.parametrize("name", SCENES, ids=lambda s: Path(s).stem)
def test_the_home_is_free_with_2_cm_and_the_hands_in_front(name):
    scene = load_scene(name)
    home = scene.home
    assert np.all(home >= scene.lower) and np.all(home <= scene.upper)
    labeller = CollisionLabeller(scene, n_threads=1)
    assert not labeller.collided(home[None])[0]
    assert labeller.distance(home[None])[0] >= HOME_CLEARANCE
    kin = scene.kinematics()
    kin.update(home)
    hands = kin.task_positions()
    robots = {r.name: r for r in scene.spec.robots}
    for arm, hand in zip(scene.arms, hands, strict=True):
        spec = next(a for a in scene.spec.arms if a.name == arm.name)
        assert spec.home is not None, f"{name}: arm '{arm.name}' has no home in its file"
        r = robots[arm.robot]
        base = pin.SE3(pin.rpy.rpyToMatrix(np.array(r.rpy)), np.array(r.xyz))
        local = base.actInv(hand)  # the hand in its robot's base frame (x: the robot's front)
        assert local[0] > 0.05, f"{name}: hand of '{arm.name}' is not in front ({local})"
        assert local[2] > 0.0, f"{name}: hand of '{arm.name}' is below its base ({local})"


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    text = (EXAMPLES / "ur10-ur3.toml").read_text()
    assert old in text
    path = tmp_path / "s.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_home_is_checked_and_is_not_in_the_fingerprint(tmp_path):
    shipped = load_scene(EXAMPLES / "ur10-ur3.toml")
    ur10 = "home = [0.0, -2.0, 2.0, -1.571, -1.571, 0.0]"
    moved = Scene(read_scene_file(_edited(tmp_path, ur10, "home = [0.1, -2.0, 2.0, 0, 0, 0]")))
    assert moved.fingerprint == shipped.fingerprint
    assert np.allclose(moved.home[:6], [0.1, -2.0, 2.0, 0.0, 0.0, 0.0])
    assert np.allclose(moved.home[6:], shipped.home[6:])
    with pytest.raises(SceneError, match="'home' has 5 values, the arm has 6 joints"):
        read_scene_file(_edited(tmp_path, ur10, "home = [0.0, -2.0, 2.0, 0.0, 0.0]"))
    with pytest.raises(SceneError, match="'home' must be a list of finite numbers"):
        read_scene_file(_edited(tmp_path, ur10, 'home = [0.0, -2.0, 2.0, 0.0, 0.0, "up"]'))
    with pytest.raises(SceneError, match="home of joint 'elbow_joint' is 9, outside its range"):
        Scene(read_scene_file(_edited(tmp_path, ur10, "home = [0.0, -2.0, 9.0, 0, 0, 0]")))
    no_home = Scene(read_scene_file(_edited(tmp_path, ur10 + "   #", "#")))
    assert np.allclose(no_home.home[:6], 0.5 * (no_home.lower[:6] + no_home.upper[:6]))
