"""Scene files and URDFs: one schema check of every key and number of a scene file, and the
URDF problems that used to pass the scene build and fail later (a zero joint axis, a zero
velocity limit), refused when the scene is built, naming the file and the joint."""

from __future__ import annotations

from pathlib import Path

import pytest

from multiarm_sca.cli import main
from multiarm_sca.scene import SceneError, load_scene
from multiarm_sca.scene.init import init_scene
from multiarm_sca.scene.spec import SCHEMA, read_scene_file
from test_robot_inputs import arm_urdf, write_scene

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "src" / "multiarm_sca" / "scene" / "scenes" / "panda-pair.toml"
SHIPPED = sorted((ROOT / "src" / "multiarm_sca" / "scene" / "scenes").glob("*.toml")) + sorted(
    (ROOT / "examples" / "scenes").glob("*.toml")
)


def _panda_with(tmp_path: Path, old: str, new: str) -> Path:
    text = PANDA.read_text()
    assert old in text
    path = tmp_path / "scene.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_scene_file_passes_the_schema(path):
    spec = read_scene_file(path)
    assert len(spec.arms) >= 2


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("xyz = [1.0, 0.0, 0.0]", "xzy = [1.0, 0.0, 0.0]",
         r"scene\.toml: robots\[1\]: unknown key 'xzy' \(did you mean 'xyz'\?"),
        ("inflation = 0.0", "inflaton = 0.0",
         r"scene\.toml: geometry: unknown key 'inflaton' \(did you mean 'inflation'\?"),
        ('task_frame = "panda_hand_tcp"', 'task_frame = "panda_hand_tcp"\ntask_frme = "x"',
         r"arms\[0\]: unknown key 'task_frme' \(did you mean 'task_frame'\?"),
        ('name = "panda-pair"', 'name = "panda-pair"\nnmae = "x"',
         r"unknown key 'nmae' \(did you mean 'name'\?"),
        ("inflation = 0.0", "inflation = 0.0\nzzz = 1",
         r"unknown key 'zzz' \(keys of \[geometry\]: mode, inflation, intra_arm\)"),
        ("xyz = [1.0, 0.0, 0.0]", "xyz = [1e300, 0.0, 0.0]",
         r"robots\[1\]\.xyz must lie within ±1000 \[m\]"),
        ("xyz = [1.0, 0.0, 0.0]", "xyz = [1.0, nan, 0.0]",
         r"robots\[1\]\.xyz must be a list of 3 finite"),
        ("rpy = [0.0, 0.0, 3.141592653589793]", "rpy = [0.0, 0.0, 180.0]",
         r"robots\[1\]\.rpy must lie within ±6\.28319 \[rad\]"),
        ("inflation = 0.0", "inflation = 5.0",
         r"geometry\.inflation must be a finite number >= 0 \[m\] \(at most 1\)"),
        ("inflation = 0.0", 'inflation = 0.0\nintra_arm = "yes"',
         "geometry.intra_arm must be true or false"),
        ('mode = "mesh"', "mode = 3", "geometry.mode must be 'mesh' or 'convex'"),
        ('srdf = "erd:panda_description/srdf/panda.srdf"', "srdf = 3",
         r"robots\[0\]: 'srdf' must be a non-empty string"),
        ('task_frame = "panda_hand_tcp"', 'task_frame = "panda_hand_tcp"\nbase_frame = 1',
         r"arms\[0\]: 'base_frame' must be a non-empty string"),
        ('[geometry]\nmode = "mesh"', 'geometry = 3\n[xgeometry]\nmode = "mesh"',
         r"unknown key 'xgeometry' \(did you mean 'geometry'\?"),
    ],
)  # fmt: skip
def test_bad_keys_and_numbers_are_refused_naming_file_table_and_key(tmp_path, old, new, message):
    with pytest.raises(SceneError, match=message):
        read_scene_file(_panda_with(tmp_path, old, new))


def test_the_schema_lists_every_key_the_reader_takes(tmp_path):
    """Every key of the shipped scenes is in :data:`SCHEMA` (so that a key added to the
    reader without its schema entry is caught)."""
    import tomllib

    for path in SHIPPED:
        data = tomllib.loads(path.read_text())
        assert set(data) <= set(SCHEMA["scene"])
        assert set(data.get("geometry", {})) <= set(SCHEMA["geometry"])
        for r in data["robots"]:
            assert set(r) <= set(SCHEMA["robots"])
        for a in data["arms"]:
            assert set(a) <= set(SCHEMA["arms"])


def test_a_scene_file_that_is_not_utf8_is_a_scene_error(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_bytes(PANDA.read_bytes().replace(b"panda-pair", b"panda-\xffpair", 1))
    with pytest.raises(SceneError, match=r"scene\.toml is not UTF-8 text \(byte 0xff at offset"):
        read_scene_file(path)


def test_a_directory_as_scene_file(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        read_scene_file(tmp_path)


# ------------------------------------------------------------------ URDFs
def test_a_zero_joint_axis_is_refused_at_build_naming_the_joint(tmp_path):
    urdf = arm_urdf().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>', 1)
    with pytest.raises(SceneError, match=r"toy\.urdf: joint 'j2' has a zero <axis xyz='0 0 0'>"):
        load_scene(write_scene(tmp_path, urdf))
    with pytest.raises(SceneError, match=r"joint 'j2' has a zero <axis"):
        init_scene([tmp_path / "toy.urdf", tmp_path / "toy.urdf"])
    bad = arm_urdf().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 one 0"/>', 1)
    with pytest.raises(SceneError, match=r"joint 'j2' has a malformed <axis xyz='0 one 0'>"):
        load_scene(write_scene(tmp_path, bad))


def test_a_zero_velocity_limit_of_an_active_joint_is_refused_naming_it(tmp_path):
    urdf = arm_urdf().replace(
        '<limit lower="-2" upper="2" effort="1" velocity="1"/>',
        '<limit lower="-2" upper="2" effort="1" velocity="0"/>',
    )
    with pytest.raises(
        SceneError, match=r"toy\.urdf: active joint 'j2' of arm 'a' has velocity limit 0"
    ):
        load_scene(write_scene(tmp_path, urdf))
    # a locked joint may have any velocity limit
    locked = arm_urdf().replace(
        '<limit lower="0" upper="0.04" effort="1" velocity="1"/>',
        '<limit lower="0" upper="0.04" effort="1" velocity="0"/>',
    )
    assert load_scene(write_scene(tmp_path, locked)).n_active == 6


def test_scene_init_lists_a_floating_joint_it_cannot_make_active(tmp_path):
    floating = (
        arm_urdf()
        .replace(
            '<joint name="j3" type="prismatic">',
            '<joint name="float_j" type="floating"><parent link="l2"/><child link="lf"/></joint>'
            '<link name="lf"/>\n<joint name="j3" type="prismatic">',
        )
        .replace('<parent link="l2"/><child link="l3"/>', '<parent link="lf"/><child link="l3"/>')
    )
    write_scene(tmp_path, floating)
    text = init_scene([tmp_path / "toy.urdf", tmp_path / "toy.urdf"])
    assert "# locked at their neutral placement (not 1-DoF, cannot be active): float_j" in text


@pytest.mark.parametrize("spacing", [0.0, -1.0, float("nan"), float("inf")])
def test_scene_init_refuses_coincident_bases(tmp_path, spacing):
    write_scene(tmp_path, arm_urdf())
    with pytest.raises(SceneError, match="base spacing must be a finite number > 0"):
        init_scene([tmp_path / "toy.urdf", tmp_path / "toy.urdf"], spacing=spacing)


def test_scene_init_spacing_0_is_a_usage_error(tmp_path, capsys):
    write_scene(tmp_path, arm_urdf())
    urdf = str(tmp_path / "toy.urdf")
    assert (
        main(["scene", "init", urdf, urdf, "--out", str(tmp_path / "s.toml"), "--spacing", "0"])
        == 2
    )
    assert "--spacing" in capsys.readouterr().err
    assert not (tmp_path / "s.toml").exists()
