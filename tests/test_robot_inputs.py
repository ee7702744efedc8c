"""Robot descriptions from anywhere: primitives and OBJ/STL meshes, package:// paths from
ROS_PACKAGE_PATH and AMENT_PREFIX_PATH, .xacro files, mimic joints, scene init, datasets that
remember their scene; and one clear line for each malformed input."""

import textwrap
from pathlib import Path

import numpy as np
import pytest

from multiarm_sca.scene import SceneError, load_scene
from multiarm_sca.scene.init import init_scene
from multiarm_sca.scene.paths import resolve_path
from multiarm_sca.scene.record import scene_from_record, scene_record
from multiarm_sca.scene.scene import Scene
from multiarm_sca.scene.spec import read_scene_file

CUBE_OBJ = """\
v -0.05 -0.05 -0.05
v 0.05 -0.05 -0.05
v 0.05 0.05 -0.05
v -0.05 0.05 -0.05
v -0.05 -0.05 0.05
v 0.05 -0.05 0.05
v 0.05 0.05 0.05
v -0.05 0.05 0.05
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""


def arm_urdf(mesh: str = "meshes/cube.obj", extra: str = "", root: str = "world") -> str:
    """A 3-joint arm: box base, cylinder, sphere and mesh links, a mimic finger, rooted at
    ``root`` with its own ``world_joint`` (as the UR URDFs of example-robot-data)."""
    return textwrap.dedent(f"""\
        <robot name="toy">
          <link name="{root}"/>
          <joint name="world_joint" type="fixed">
            <parent link="{root}"/><child link="base_link"/>
          </joint>
          <link name="base_link">
            <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
          </link>
          <joint name="j1" type="continuous">
            <parent link="base_link"/><child link="l1"/>
            <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
            <limit effort="1" velocity="1"/>
          </joint>
          <link name="l1">
            <collision><origin xyz="0 0 0.15"/>
              <geometry><cylinder radius="0.04" length="0.3"/></geometry></collision>
          </link>
          <joint name="j2" type="revolute">
            <parent link="l1"/><child link="l2"/>
            <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
            <limit lower="-2" upper="2" effort="1" velocity="1"/>
          </joint>
          <link name="l2">
            <collision><origin xyz="0.15 0 0"/>
              <geometry><sphere radius="0.05"/></geometry></collision>
          </link>
          <joint name="j3" type="prismatic">
            <parent link="l2"/><child link="l3"/>
            <origin xyz="0.3 0 0"/><axis xyz="1 0 0"/>
            <limit lower="0" upper="0.2" effort="1" velocity="0.5"/>
          </joint>
          <link name="l3">
            <collision><geometry><mesh filename="{mesh}"/></geometry></collision>
          </link>
          <joint name="finger_a" type="prismatic">
            <parent link="l3"/><child link="fa"/><axis xyz="0 1 0"/>
            <limit lower="0" upper="0.04" effort="1" velocity="1"/>
          </joint>
          <link name="fa"/>
          <joint name="finger_b" type="prismatic">
            <parent link="l3"/><child link="fb"/><axis xyz="0 1 0"/>
            <limit lower="-0.04" upper="0.04" effort="1" velocity="1"/>
            <mimic joint="finger_a" multiplier="-1" offset="0.01"/>
          </joint>
          <link name="fb"/>
          {extra}
        </robot>
        """)


SCENE = """\
name = "toy-pair"

[[robots]]
name = "a"
urdf = "{urdf}"
fixed = {{ finger_a = 0.03 }}

[[robots]]
name = "b"
urdf = "{urdf}"
xyz = [0.7, 0.0, 0.0]
rpy = [0.0, 0.0, 3.141592653589793]

[[arms]]
name = "a"
robot = "a"
joints = {joints}
task_frame = "l3"

[[arms]]
name = "b"
robot = "b"
joints = ["j1", "j2", "j3"]
task_frame = "l3"
"""


def write_scene(tmp_path: Path, urdf_text: str | None = None, urdf_name="toy.urdf", **kw) -> Path:
    (tmp_path / "meshes").mkdir(exist_ok=True)
    (tmp_path / "meshes" / "cube.obj").write_text(CUBE_OBJ)
    if urdf_text is not None:
        (tmp_path / urdf_name).write_text(urdf_text)
    scene = tmp_path / "scene.toml"
    fields = {"urdf": urdf_name, "joints": '["j1", "j2", "j3"]'} | kw
    scene.write_text(SCENE.format(**fields))
    return scene


def test_primitives_obj_mesh_world_root_and_mimic(tmp_path):
    scene = Scene(read_scene_file(write_scene(tmp_path, arm_urdf())))
    kinds = sorted({type(g.geometry).__name__ for g in scene.geom_model.geometryObjects})
    assert {"Box", "Cylinder", "Sphere"} <= set(kinds) and any("BVH" in k for k in kinds)
    assert scene.n_active == 6
    # the continuous j1 became revolute within [-pi, pi]
    assert scene.lower[0] == pytest.approx(-np.pi) and scene.upper[0] == pytest.approx(np.pi)
    # a locked mimic joint follows its source: -1 * 0.03 + 0.01 for robot a, 0.01 for b
    assert scene.fixed_values["a/finger_b"] == pytest.approx(-0.02)
    assert scene.fixed_values["b/finger_b"] == pytest.approx(0.01)
    # the arms reach each other: the bases are 0.7 m apart, the arms 0.75 m long
    q = scene.home.copy()
    q[:] = [0, 0, 0.2, 0, 0, 0.2]  # both horizontal, towards each other
    from multiarm_sca.sampling import CollisionLabeller

    assert CollisionLabeller(scene).label(q[None])[0] == -1
    q[0] = q[3] = np.pi / 2  # turned sideways, apart
    assert CollisionLabeller(scene).label(q[None])[0] == 1


def test_stl_mesh_and_base_root(tmp_path):
    stl = resolve_path("erd:panda_description/meshes/collision/link1.stl", None)
    scene = Scene(read_scene_file(write_scene(tmp_path, arm_urdf(mesh=str(stl), root="base"))))
    assert any(str(stl) in str(p) for p in scene.urdf_xml.split('"'))


def test_package_paths_from_ros_and_ament(tmp_path, monkeypatch):
    pkg = tmp_path / "ws" / "src" / "toy_description"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "package.xml").write_text("<package/>")
    (pkg / "meshes" / "cube.obj").write_text(CUBE_OBJ)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws"))
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    assert resolve_path("package://toy_description/meshes/cube.obj", None) == (
        pkg / "meshes" / "cube.obj"
    )
    share = tmp_path / "install" / "share" / "toy_moveit"
    share.mkdir(parents=True)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    assert resolve_path("package://toy_moveit/x.stl", None) == share / "x.stl"
    urdf = arm_urdf(mesh="package://toy_description/meshes/cube.obj")
    scene = Scene(read_scene_file(write_scene(tmp_path, urdf)))
    assert str(pkg / "meshes" / "cube.obj") in scene.urdf_xml


def test_xacro_with_arguments(tmp_path):
    pytest.importorskip("xacro")
    body = arm_urdf().replace('<cylinder radius="0.04"', '<cylinder radius="${radius}"')
    body = body.replace(
        '<robot name="toy">',
        (
            '<robot name="toy" xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
            '  <xacro:arg name="r" default="0.04"/>\n'
            '  <xacro:property name="radius" value="$(arg r)"/>'
        ),
    )
    path = write_scene(tmp_path, body, urdf_name="toy.urdf.xacro")
    text = path.read_text().replace(
        'urdf = "toy.urdf.xacro"', 'urdf = "toy.urdf.xacro"\nxacro_args = { r = 0.06 }', 1
    )
    path.write_text(text)
    scene = Scene(read_scene_file(path))
    radii = sorted(
        round(g.geometry.radius, 3)
        for g in scene.geom_model.geometryObjects
        if type(g.geometry).__name__ == "Cylinder"
    )
    assert radii == [0.04, 0.06]  # robot a with r = 0.06, robot b with the default
    bad = tmp_path / "bad.urdf.xacro"
    bad.write_text(
        '<robot xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:nope/>${undefined_thing}</robot>'
    )
    path.write_text(text.replace("toy.urdf.xacro", "bad.urdf.xacro"))
    with pytest.raises(SceneError, match=r"bad\.urdf\.xacro: xacro failed") as info:
        Scene(read_scene_file(path))
    assert "\n" not in str(info.value)


MALFORMED = {
    "missing file": (None, r"URDF not found: .*toy\.urdf"),
    "not xml": ("<robot><link name='x'>", r"invalid URDF XML in .*toy\.urdf"),
    "not a robot": ("<sdf/>", r"toy\.urdf: not a URDF \(root element <sdf>"),
    "duplicate link": (
        arm_urdf(extra='<link name="l1"/>'),
        r"toy\.urdf: duplicate link name 'l1'",
    ),
    "unknown parent": (
        arm_urdf(
            extra='<joint name="x" type="fixed"><parent link="nope"/><child link="fb2"/></joint>'
            '<link name="fb2"/>'
        ),
        r"toy\.urdf: joint 'x' names unknown parent link 'nope'",
    ),
    "joint without child": (
        arm_urdf(extra='<joint name="x" type="fixed"><parent link="l1"/></joint>'),
        r"toy\.urdf: malformed URDF <child> of joint 'x' \(missing 'link'\)",
    ),
    "unknown type": (
        arm_urdf(
            extra='<joint name="x" type="hinge"><parent link="l1"/><child link="c"/></joint>'
            '<link name="c"/>'
        ),
        r"toy\.urdf: joint 'x' has unknown type 'hinge'",
    ),
    "two roots": (
        arm_urdf(extra='<link name="floating_thing"/>'),
        r"toy\.urdf: expected one root link",
    ),
    "mesh missing": (
        arm_urdf(mesh="meshes/nope.stl"),
        r"toy\.urdf: link 'l3': mesh not found: .*nope\.stl",
    ),
    "mesh format": (arm_urdf(mesh="meshes/cube.step"), r"toy\.urdf: .*link 'l3'.*"),
    "unknown package": (
        arm_urdf(mesh="package://no_such_pkg/m.stl"),
        r"cannot resolve package 'no_such_pkg'",
    ),
    "mimic unknown": (
        arm_urdf().replace('<mimic joint="finger_a"', '<mimic joint="finger_z"'),
        r"toy\.urdf: joint 'finger_b' mimics unknown joint 'finger_z'",
    ),
    "bad mimic number": (
        arm_urdf().replace('multiplier="-1"', 'multiplier="minus one"'),
        r"toy\.urdf: <mimic> of joint 'finger_b' has a non-numeric multiplier",
    ),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_urdf_one_line(tmp_path, case, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    text, pattern = MALFORMED[case]
    path = write_scene(tmp_path, text)
    if case == "mesh format":
        (tmp_path / "meshes" / "cube.step").write_text("solid")
        pattern = r"toy\.urdf: link 'l3': mesh .*unsupported format '\.step'"
    with pytest.raises(SceneError, match=pattern) as info:
        Scene(read_scene_file(path))
    assert "\n" not in str(info.value)


def test_mimic_joint_cannot_be_active(tmp_path):
    path = write_scene(tmp_path, arm_urdf(), joints='["j1", "j2", "j3", "finger_b"]')
    with pytest.raises(SceneError, match=r"toy\.urdf: joint 'finger_b' mimics 'finger_a'"):
        Scene(read_scene_file(path))
    path = write_scene(tmp_path, arm_urdf(), joints='["j1", "j2", "j3", "finger_a"]')
    with pytest.raises(SceneError, match=r"joint 'finger_b' mimics the active joint 'finger_a'"):
        Scene(read_scene_file(path))


def test_robot_name_with_separator(tmp_path):
    path = write_scene(tmp_path, arm_urdf())
    path.write_text(path.read_text().replace('name = "a"\nurdf', 'name = "a/x"\nurdf', 1))
    with pytest.raises(SceneError, match=r"robots\[0\]: 'name' must be non-empty and without '/'"):
        read_scene_file(path)


def test_scene_init_detects_arms(tmp_path):
    panda = resolve_path("erd:panda_description/urdf/panda.urdf", None)
    ur5 = resolve_path("erd:ur_description/urdf/ur5_robot.urdf", None)
    baxter = resolve_path("erd:baxter_description/urdf/baxter.urdf", None)
    text = init_scene([panda, ur5], "mixed")
    out = tmp_path / "mixed.toml"
    out.write_text(text)
    scene = load_scene(out)
    assert [a.joints for a in scene.arms] == [
        tuple(f"panda_joint{k}" for k in range(1, 8)),
        (
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        ),
    ]
    assert [a.task_frame for a in scene.arms] == ["panda/panda_hand_tcp", "ur5/tool0"]
    assert 'srdf = "erd:panda_description/srdf/panda.srdf"' in text
    assert "feature_frames = " in text
    dual = init_scene([baxter], "dual")
    assert dual.count("[[arms]]") == 2 and 'name = "left"' in dual and 'name = "right"' in dual
    with pytest.raises(SceneError, match=r"panda\.urdf: found 1 arm; a scene needs two or more"):
        init_scene([panda])
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "cube.obj").write_text(CUBE_OBJ)
    stub = tmp_path / "stub.urdf"
    stub.write_text('<robot name="s"><link name="a"/></robot>')
    with pytest.raises(SceneError, match=r"stub\.urdf: no arm chain"):
        init_scene([stub, panda])


def test_scene_init_command(tmp_path):
    from multiarm_sca.cli import main

    out = tmp_path / "s.toml"
    argv = ["scene", "init", "erd:ur_description/urdf/ur5_robot.urdf"]
    argv += ["erd:xarm_description/urdf/xarm7.urdf", "--out", str(out)]
    assert main(argv) == 0
    assert len(load_scene(out).arms) == 2
    assert main(argv) != 0  # does not overwrite


def test_scene_record_finds_and_refuses(tmp_path):
    path = write_scene(tmp_path, arm_urdf())
    scene = load_scene(path)
    record = scene_record(scene)
    found = scene_from_record(scene.name, record, scene.fingerprint, "dataset d")
    assert found.fingerprint == scene.fingerprint
    # the scene file gone: rebuilt from the recorded spec
    moved = tmp_path / "gone.toml"
    path.rename(moved)
    assert scene_from_record(scene.name, record, scene.fingerprint, "dataset d").fingerprint == (
        scene.fingerprint
    )
    # the scene file edited: refused, naming what and why
    moved.rename(path)
    path.write_text(path.read_text().replace("xyz = [0.7,", "xyz = [0.8,"))
    with pytest.raises(SceneError, match=r"dataset d was made for scene 'toy-pair' .* changed"):
        scene_from_record(scene.name, record, scene.fingerprint, "dataset d")


def test_dataset_and_model_remember_their_scene(tmp_path):
    from multiarm_sca.learning.data import DataRequest, load_pair_data
    from multiarm_sca.sampling import UniformSampler, generate_dataset

    path = write_scene(tmp_path, arm_urdf())
    scene = load_scene(path)
    out = tmp_path / "d.zarr"
    generate_dataset(scene, UniformSampler(), 64, out, workers=1, progress=False, features=True)
    data = load_pair_data(out, None, DataRequest())
    assert data.scene.fingerprint == scene.fingerprint
    path.write_text(path.read_text().replace("xyz = [0.7,", "xyz = [0.9,"))
    from multiarm_sca.learning.errors import TrainingDataError

    with pytest.raises(TrainingDataError, match=r"changed"):
        load_pair_data(out, None, DataRequest())
