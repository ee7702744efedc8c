"""Every malformed scene file fails with one line naming the problem (edits of an example scene
made by ``scene init``)."""

from pathlib import Path

import pytest

from multiarm_sca.cli import main
from multiarm_sca.scene import load_scene
from multiarm_sca.scene.errors import SceneError

SCENE = Path(__file__).resolve().parents[1] / "examples" / "scenes" / "z1-pair.toml"

#: (old text, new text, expected message)
CASES = {
    "placement length": (
        "xyz = [0.7, 0.0, 0.0]",
        "xyz = [0.7, 0.0]",
        r"robots\[1\]\.xyz must be a list of 3 finite numbers",
    ),
    "placement value": (
        "rpy = [0.0, 0.0, 3.14",
        'rpy = [0.0, 0.0, "x", 3.14',
        r"robots\[1\]\.rpy must be a list of 3",
    ),
    "unknown robot": ('robot = "z1-b"', 'robot = "z1-c"', r"arms\[1\]: unknown robot 'z1-c'"),
    "duplicate robot": ('name = "z1-b"', 'name = "z1-a"', r"robot names must be unique"),
    "unknown joint": (
        'joints = ["joint1"',
        'joints = ["jointX"',
        r"arm 'z1-a' has no joint 'jointX' in z1\.urdf",
    ),
    "joint twice": (
        'joints = ["joint1", "joint2"',
        'joints = ["joint1", "joint1"',
        r"joint 'z1-a/joint1' is listed twice",
    ),
    "unknown key point": (
        '"joint6", "gripperStator", "link00',
        '"joint6", "nosuch", "link00',
        r"arm 'z1-a' has no frame 'nosuch'",
    ),
    "centre without geometry": (
        '"link00@centre"',
        '"nolink@centre"',
        r"key point 'nolink@centre' needs link 'nolink'",
    ),
    "unknown task frame": (
        'task_frame = "gripperStator"',
        'task_frame = "nope"',
        r"arm 'z1-a' has no task frame 'nope'",
    ),
    "fixed not a number": (
        "fixed = {}",
        'fixed = { jointGripper = "a" }',
        r"fixed value of joint 'jointGripper' must be a finite number",
    ),
    "fixed unknown joint": (
        "fixed = {}",
        "fixed = { nojoint = 0.1 }",
        r"fixed joint 'nojoint' not in robot 'z1-a'",
    ),
    "fixed and active": (
        "fixed = {}",
        "fixed = { joint1 = 0.1 }",
        r"joint 'joint1' is active and fixed",
    ),
    "fixed out of limits": (
        "fixed = {}",
        "fixed = { jointGripper = 99.0 }",
        r"fixed value 99 of joint 'jointGripper' is outside its limits",
    ),
    "geometry mode": (
        'mode = "mesh"',
        'mode = "meshy"',
        r"geometry\.mode must be 'mesh' or 'convex'",
    ),
    "inflation": (
        "inflation = 0.0",
        "inflation = -1.0",
        r"geometry\.inflation must be a finite number >= 0",
    ),
    "toml syntax": ("[geometry]", "[geometry", r"invalid TOML in scene file"),
    "missing urdf": (
        "erd:z1_description/urdf/z1.urdf",
        "erd:z1_description/urdf/z9.urdf",
        r"URDF not found: .*z9\.urdf",
    ),
}


def _bad_scene(tmp_path, case: str) -> Path:
    old, new, _ = CASES[case]
    text = SCENE.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_scene_file_one_line(tmp_path, case):
    path = _bad_scene(tmp_path, case)
    with pytest.raises(SceneError, match=CASES[case][2]) as err:
        load_scene(path)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("case", ["joint twice", "unknown task frame"])
def test_scene_show_prints_one_error_line(tmp_path, case, capsys):
    assert main(["scene", "show", str(_bad_scene(tmp_path, case))]) != 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
