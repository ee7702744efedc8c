"""A first scene file from URDFs (``multiarm-sca scene init``): the arm chains of each URDF, their
joints, task frames and key-point frames, and placeholder base placements for the user to edit.

An arm is a serial chain of at least :data:`MIN_ARM_JOINTS` revolute, continuous or prismatic
joints (mimic joints excluded) that ends where the tree branches into several moving subtrees
(the fingers of a gripper) or at a leaf; a trailing joint named like a gripper (``gripper``,
``finger``, ``jaw``) is left out. A URDF with several such chains (a dual-arm robot) gives
several arms. The task frame is the link reached from the chain's last link through fixed
joints whose name says tool centre point (``tcp``, ``tool0``, ``tool``, ``eef``, ``ee``...),
else the deepest such link.
"""

from __future__ import annotations

import math
import re
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.paths import example_robot_data_share
from multiarm_sca.scene.urdf import _check_structure, read_urdf

#: fewest joints of a chain that counts as an arm
MIN_ARM_JOINTS = 3
#: base spacing of the placeholder placements [m]
SPACING = 1.0
MOVING = ("revolute", "continuous", "prismatic")
#: URDF joint types with several coordinates: never in an arm, locked where the URDF puts them
MULTI_DOF = ("floating", "planar")
_GRIPPER = re.compile(r"gripper|finger|jaw", re.IGNORECASE)
_TOOL_WORDS = ("tcp", "tool0", "tool", "eef", "end_effector", "ee_link", "ee", "gripper", "hand")


@dataclass(frozen=True)
class ProposedArm:
    """An arm chain found in a URDF: its moving joints (root to tip) and its task frame."""

    joints: tuple[str, ...]
    task_frame: str


def detect_arms(root: ET.Element, where: Path) -> list[ProposedArm]:
    """The arm chains of one URDF (see the module docstring), in tree order."""
    _, joints, root_link = _check_structure(root, where)
    children: dict[str, list[ET.Element]] = {}
    for jt in joints:
        parent = jt.find("parent")
        assert parent is not None
        children.setdefault(str(parent.get("link")), []).append(jt)

    def child(jt: ET.Element) -> str:
        el = jt.find("child")
        assert el is not None
        return str(el.get("link"))

    def moving(jt: ET.Element) -> bool:
        return jt.get("type") in MOVING and jt.find("mimic") is None

    memo: dict[str, bool] = {}

    def has_motion(link: str) -> bool:
        if link not in memo:
            memo[link] = any(
                jt.get("type") != "fixed" or has_motion(child(jt)) for jt in children.get(link, [])
            )
        return memo[link]

    chains: list[list[ET.Element]] = []

    def walk(link: str, chain: list[ET.Element]) -> None:
        while True:
            branches = [
                jt
                for jt in children.get(link, [])
                if jt.get("type") != "fixed" or has_motion(child(jt))
            ]
            if len(branches) != 1:
                break
            jt = branches[0]
            if moving(jt):
                chain = [*chain, jt]
            link = child(jt)
        chains.append(chain)
        for jt in branches:
            walk(child(jt), [jt] if moving(jt) else [])

    walk(root_link, [])
    arms = []
    for chain in chains:
        while chain and _GRIPPER.search(str(chain[-1].get("name"))):
            chain = chain[:-1]
        if len(chain) >= MIN_ARM_JOINTS:
            names = tuple(str(jt.get("name")) for jt in chain)
            arms.append(ProposedArm(names, _task_frame(child(chain[-1]), children, child)))
    return arms


def _task_frame(link: str, children: dict[str, list[ET.Element]], child) -> str:
    """The link reached from ``link`` through fixed joints that names a tool point best."""
    found: list[tuple[str, int]] = []
    stack = [(link, 0)]
    while stack:
        name, depth = stack.pop()
        found.append((name, depth))
        for jt in children.get(name, []):
            if jt.get("type") == "fixed":
                stack.append((child(jt), depth + 1))

    def score(item: tuple[str, int]) -> tuple[int, int]:
        name, depth = item
        low = name.lower()
        rank = next((k for k, w in enumerate(_TOOL_WORDS) if w in low), len(_TOOL_WORDS))
        return (rank, -depth)

    return min(found, key=score)[0]


def _scene_path(urdf: Path) -> str:
    """``erd:...`` for a file of example-robot-data, else the absolute path."""
    try:
        robots = example_robot_data_share() / "example-robot-data" / "robots"
        return "erd:" + urdf.resolve().relative_to(robots).as_posix()
    except (SceneError, ValueError):
        return str(urdf.resolve())


def _srdf_next_to(urdf: Path) -> Path | None:
    for cand in (urdf.parent.parent / "srdf" / f"{urdf.stem}.srdf", urdf.with_suffix(".srdf")):
        if cand.is_file():
            return cand
    return None


def _ident(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-") or "robot"


def _arm_name(joints: tuple[str, ...], fallback: str) -> str:
    """The common prefix of the joint names (``left_s0``, ``left_s1``... → ``left``)."""
    prefix = joints[0]
    for j in joints[1:]:
        while not j.startswith(prefix):
            prefix = prefix[:-1]
    prefix = prefix.rstrip("_-")
    return _ident(prefix) if len(prefix) >= 2 else fallback


def _toml_list(items) -> str:
    return "[" + ", ".join(f'"{x}"' for x in items) + "]"


def init_scene(
    urdfs: list[Path],
    name: str = "my-scene",
    spacing: float = SPACING,
    xacro_args: dict[str, str] | None = None,
) -> str:
    """The text of a scene TOML for the given URDFs (``.xacro`` files are expanded with
    ``xacro_args``): one robot per file, bases ``spacing`` [m] apart along x (placeholders to
    edit), one arm per detected chain.

    Raises:
        SceneError: a file is unreadable or has no arm chain (one line naming it).
    """
    if not urdfs:
        raise SceneError("scene init needs at least one URDF")
    if not (isinstance(spacing, int | float) and math.isfinite(spacing) and spacing > 0):
        raise SceneError(
            f"scene init: the base spacing must be a finite number > 0 [m] (0 puts every base "
            f"at the origin), got {spacing!r}"
        )
    lines = [
        f'name = "{_ident(name)}"',
        "",
        "[geometry]",
        'mode = "mesh"',
        "inflation = 0.0",
    ]
    arm_lines: list[str] = []
    used: set[str] = set()
    arm_names: set[str] = set()
    n_arms = 0
    for k, urdf in enumerate(urdfs):
        root, _ = read_urdf(urdf, xacro_args)
        arms = detect_arms(root, urdf)
        if not arms:
            raise SceneError(
                f"{urdf}: no arm chain of {MIN_ARM_JOINTS} or more revolute/prismatic joints"
            )
        rname, n = _ident(root.get("name") or urdf.stem), 1
        while rname in used:
            n += 1
            rname = f"{_ident(root.get('name') or urdf.stem)}-{n}"
        used.add(rname)
        lines += ["", "[[robots]]", f'name = "{rname}"', f'urdf = "{_scene_path(urdf)}"']
        srdf = _srdf_next_to(urdf)
        if srdf is not None:
            lines.append(f'srdf = "{_scene_path(srdf)}"')
        if xacro_args and urdf.suffix == ".xacro":
            pairs = ", ".join(f'{a} = "{v}"' for a, v in sorted(xacro_args.items()))
            lines.append(f"xacro_args = {{ {pairs} }}")
        lines.append(f"xyz = [{k * spacing!r}, 0.0, 0.0]   # [m] place the base")
        lines.append("rpy = [0.0, 0.0, 0.0]   # [rad] roll pitch yaw")
        chained = {j for a in arms for j in a.joints}
        others = [
            str(jt.get("name"))
            for jt in root.findall("joint")
            if jt.get("type") in MOVING
            and jt.find("mimic") is None
            and jt.get("name") not in chained
        ]
        if others:
            lines.append(f"# locked at 0 unless set here: {', '.join(others)}")
            lines.append("fixed = {}")
        multi = [str(jt.get("name")) for jt in root.findall("joint") if jt.get("type") in MULTI_DOF]
        if multi:
            lines.append(
                f"# locked at their neutral placement (not 1-DoF, cannot be active): "
                f"{', '.join(multi)}"
            )
        for i, arm in enumerate(arms):
            aname = rname if len(arms) == 1 else _arm_name(arm.joints, f"{rname}-{i}")
            if aname in arm_names:
                aname = f"{rname}-{aname}"
            arm_names.add(aname)
            n_arms += 1
            arm_lines += [
                "",
                "[[arms]]",
                f'name = "{aname}"',
                f'robot = "{rname}"',
                f"joints = {_toml_list(arm.joints)}",
                f'task_frame = "{arm.task_frame}"',
            ]
    if n_arms < 2:
        raise SceneError(
            f"{', '.join(map(str, urdfs))}: found {n_arms} arm; a scene needs two or more"
        )
    text = "\n".join(lines + arm_lines) + "\n"
    return _with_key_points(text)


def _with_key_points(text: str) -> str:
    """The scene text with each arm's key-point frames written out (so that they stay what the
    models are trained on if the defaults change): the automatic joint origins, then the link
    centres that cover far or unseen geometry (:func:`~multiarm_sca.scene.keycover.
    covering_frames`)."""
    from multiarm_sca.scene.keycover import covering_frames
    from multiarm_sca.scene.scene import Scene
    from multiarm_sca.scene.spec import spec_from_dict

    scene = Scene(spec_from_dict(tomllib.loads(text), None, "scene init"))
    extra = [covering_frames(scene, a) for a in range(len(scene.arms))]
    out: list[str] = []
    arm = -1
    for line in text.splitlines():
        out.append(line)
        if line == "[[arms]]":
            arm += 1
        elif line.startswith("task_frame = ") and arm >= 0:
            names = (*scene.arms[arm].feature_frames, *extra[arm])
            frames = [f.split("/", 1)[1] for f in names]
            out.append(f"feature_frames = {_toml_list(frames)}   # key points of the model")
    return "\n".join(out) + "\n"
