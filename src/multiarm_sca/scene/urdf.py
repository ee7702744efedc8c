"""Merge several URDFs into one model: prefixed names, world placements, absolute mesh paths."""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.paths import resolve_path
from multiarm_sca.scene.spec import SceneSpec

SEP = "/"
WORLD = "world"


def prefixed(robot: str, name: str) -> str:
    return f"{robot}{SEP}{name}"


#: mesh formats the collision loader (assimp, through coal) reads
MESH_FORMATS = (".stl", ".dae", ".obj", ".ply")
#: URDF joint types
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


def _name(el: ET.Element | None, attr: str, where: Path, element: str = "element") -> str:
    value = el.get(attr) if el is not None else None
    if not value:
        raise SceneError(f"{where}: malformed URDF {element} (missing '{attr}')")
    return value


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def expand_xacro(path: Path, args: dict[str, str]) -> str:
    """The URDF XML a ``.xacro`` file expands to with the given arguments (``xacro`` package).

    Raises:
        SceneError: the package is missing or the expansion fails (one line naming the file).
    """
    try:
        import xacro  # type: ignore[import-untyped]
    except ImportError:
        raise SceneError(
            f"{path}: reading .xacro files needs the 'xacro' package (pip install xacro)"
        ) from None
    try:
        doc = xacro.process_file(str(path), mappings=dict(args))
    except (Exception, SystemExit) as exc:  # xacro raises its own XacroException, or exits
        raise SceneError(f"{path}: xacro failed: {_one_line(exc) or type(exc).__name__}") from None
    return str(doc.toxml())


def read_urdf(path: Path, xacro_args: dict[str, str] | None = None) -> tuple[ET.Element, str]:
    """The root element of a URDF (``.xacro`` files are expanded first) and the SHA-256 that
    identifies it: of the file itself, or of its expansion for a ``.xacro`` file.

    Raises:
        SceneError: the file is missing, is not XML, or is not a ``<robot>``.
    """
    if not path.is_file():
        raise SceneError(f"URDF not found: {path}")
    try:
        if path.suffix == ".xacro":
            text = expand_xacro(path, xacro_args or {})
            digest = hashlib.sha256(text.encode()).hexdigest()
            root = ET.fromstring(text)
        else:
            data = path.read_bytes()
            digest = hashlib.sha256(data).hexdigest()
            root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise SceneError(f"invalid URDF XML in {path}: {exc}") from None
    if root.tag != "robot":
        raise SceneError(f"{path}: not a URDF (root element <{root.tag}>, expected <robot>)")
    return root, digest


def _check_structure(
    root: ET.Element, where: Path
) -> tuple[list[ET.Element], list[ET.Element], str]:
    """The links and joints of one URDF, checked (unique names, known types, parents and
    children and mimicked joints that exist, one tree), and its root link."""
    links = root.findall("link")
    joints = root.findall("joint")
    link_names = [_name(lk, "name", where, "<link>") for lk in links]
    joint_names = [_name(jt, "name", where, "<joint>") for jt in joints]
    for kind, names in (("link", link_names), ("joint", joint_names)):
        seen: set[str] = set()
        for n in names:
            if n in seen:
                raise SceneError(f"{where}: duplicate {kind} name '{n}'")
            seen.add(n)
    known = set(link_names)
    children: set[str] = set()
    for jt, jname in zip(joints, joint_names, strict=True):
        jtype = jt.get("type")
        if jtype not in JOINT_TYPES:
            raise SceneError(f"{where}: joint '{jname}' has unknown type {jtype!r}")
        for tag in ("parent", "child"):
            link = _name(jt.find(tag), "link", where, f"<{tag}> of joint '{jname}'")
            if link not in known:
                raise SceneError(f"{where}: joint '{jname}' names unknown {tag} link '{link}'")
        child = _name(jt.find("child"), "link", where)
        if child in children:
            raise SceneError(f"{where}: link '{child}' is the child of two joints")
        children.add(child)
        if jtype in ("revolute", "continuous", "prismatic"):
            _check_axis(jt, jname, where)
        mimic = jt.find("mimic")
        if mimic is not None:
            src = _name(mimic, "joint", where, f"<mimic> of joint '{jname}'")
            if src not in joint_names:
                raise SceneError(f"{where}: joint '{jname}' mimics unknown joint '{src}'")
    if not links:
        raise SceneError(f"{where}: URDF has no <link>")
    roots = [n for n in link_names if n not in children]
    if len(roots) != 1:
        raise SceneError(f"{where}: expected one root link, found {roots}")
    return links, joints, roots[0]


def _check_axis(joint: ET.Element, jname: str, where: Path) -> None:
    """A moving joint's ``<axis xyz>`` (default 1 0 0) must be three finite numbers, not all
    zero: a zero axis makes a joint that moves nothing (Pinocchio normalises it to NaN)."""
    axis = joint.find("axis")
    if axis is None or axis.get("xyz") is None:
        return
    raw = axis.get("xyz", "")
    try:
        xyz = [float(v) for v in raw.split()]
    except ValueError:
        xyz = []
    if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
        raise SceneError(f"{where}: joint '{jname}' has a malformed <axis xyz={raw!r}>")
    if math.hypot(*xyz) < 1e-12:
        raise SceneError(
            f"{where}: joint '{jname}' has a zero <axis xyz={raw!r}> (a direction is needed)"
        )


@dataclass(frozen=True)
class MergedUrdf:
    """The URDF that holds every robot of a scene.

    Attributes:
        xml: its text.
        meshes: the mesh files of each robot.
        roots: the root link of each robot (prefixed).
        urdf_hashes: SHA-256 of each robot's URDF (of the expansion for ``.xacro``).
        mimic: for each mimic joint (prefixed): (mimicked joint (prefixed), multiplier, offset).
    """

    xml: str
    meshes: dict[str, list[Path]]
    roots: dict[str, str]
    urdf_hashes: dict[str, str]
    mimic: dict[str, tuple[str, float, float]]

    def __iter__(self):
        """``xml, meshes, roots = merge_urdfs(spec)`` as before the other fields."""
        return iter((self.xml, self.meshes, self.roots))


def _mount_joint_name(robot: str, taken: set[str]) -> str:
    """``<robot>/world_joint``, or, if the robot already has a joint of that name (every UR
    URDF of example-robot-data does), ``<robot>/world_joint_1`` etc."""
    name, k = prefixed(robot, "world_joint"), 0
    while name in taken:
        k += 1
        name = prefixed(robot, f"world_joint_{k}")
    return name


def _float_attr(el: ET.Element, attr: str, default: float, where: Path, what: str) -> float:
    raw = el.get(attr)
    if raw is None:
        return default
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise SceneError(f"{where}: {what} has a non-numeric {attr} {raw!r}")
    return value


def _as_revolute(joint: ET.Element) -> None:
    """Make an active continuous joint a revolute one (one coordinate, as q needs): within its
    ``<limit>`` lower/upper if the URDF gives them, else [−π, π] [rad]."""
    joint.set("type", "revolute")
    limit = joint.find("limit")
    if limit is None:
        limit = ET.SubElement(joint, "limit", {"effort": "0", "velocity": "0"})
    if limit.get("lower") is None or limit.get("upper") is None:
        limit.set("lower", repr(-math.pi))
        limit.set("upper", repr(math.pi))


def merge_urdfs(spec: SceneSpec) -> MergedUrdf:
    """Build the XML of one URDF holding every robot of ``spec``.

    Every link, joint and material name is prefixed with ``<robot>/``; each robot's root link
    (whatever its name: ``world``, ``base``...) hangs from a common ``world`` link by a fixed
    joint at its placement. Visual elements are kept for the viewer
    (``pin.GeometryType.VISUAL``) when their meshes exist, dropped when not; only the collision
    meshes are checked and returned (they identify the scene). Mesh paths are made absolute.

    Raises:
        SceneError: one line naming the file and the element at fault.
    """
    out = ET.Element("robot", {"name": spec.name})
    ET.SubElement(out, "link", {"name": WORLD})
    meshes: dict[str, list[Path]] = {}
    roots: dict[str, str] = {}
    hashes: dict[str, str] = {}
    mimics: dict[str, tuple[str, float, float]] = {}
    for robot in spec.robots:
        root, hashes[robot.name] = read_urdf(robot.urdf, robot.xacro_args)
        base_dir = robot.urdf.parent
        links, joints, root_link = _check_structure(root, robot.urdf)
        roots[robot.name] = prefixed(robot.name, root_link)
        for mat in root.findall("material"):
            mat.set("name", prefixed(robot.name, _name(mat, "name", robot.urdf)))
            out.append(mat)
        found: list[Path] = []
        for lk in links:
            lname = _name(lk, "name", robot.urdf)
            new = ET.SubElement(out, "link", {"name": prefixed(robot.name, lname)})
            for child in lk:
                if child.tag == "visual":
                    if _visual_meshes_exist(child, base_dir):
                        for mat in child.iter("material"):
                            if mat.get("name"):
                                mat.set("name", prefixed(robot.name, mat.get("name", "")))
                        new.append(child)
                    continue
                new.append(child)
                for mesh in child.iter("mesh"):
                    filename = mesh.get("filename", "")
                    if not filename:
                        raise SceneError(
                            f"{robot.urdf}: link '{lname}' has a <mesh> without filename"
                        )
                    path = resolve_path(filename, base_dir)
                    if not path.is_file():
                        raise SceneError(f"{robot.urdf}: link '{lname}': mesh not found: {path}")
                    if path.suffix.lower() not in MESH_FORMATS:
                        raise SceneError(
                            f"{robot.urdf}: link '{lname}': mesh {path.name} has an unsupported "
                            f"format {path.suffix!r} (supported: {', '.join(MESH_FORMATS)})"
                        )
                    mesh.set("filename", str(path))
                    found.append(path)
        taken: set[str] = set()
        active = {j for arm in spec.arms if arm.robot == robot.name for j in arm.joints}
        for jt in joints:
            jname = _name(jt, "name", robot.urdf)
            if jname in active and jt.get("type") == "continuous":
                _as_revolute(jt)
            jt.set("name", prefixed(robot.name, jname))
            taken.add(prefixed(robot.name, jname))
            for tag in ("parent", "child"):
                el = jt.find(tag)
                link = _name(el, "link", robot.urdf)
                assert el is not None
                el.set("link", prefixed(robot.name, link))
            mimic = jt.find("mimic")
            if mimic is not None:
                src = prefixed(robot.name, _name(mimic, "joint", robot.urdf))
                mimic.set("joint", src)
                what = f"<mimic> of joint '{jname}'"
                mimics[prefixed(robot.name, jname)] = (
                    src,
                    _float_attr(mimic, "multiplier", 1.0, robot.urdf, what),
                    _float_attr(mimic, "offset", 0.0, robot.urdf, what),
                )
            out.append(jt)
        fix = ET.SubElement(
            out, "joint", {"name": _mount_joint_name(robot.name, taken), "type": "fixed"}
        )
        ET.SubElement(fix, "parent", {"link": WORLD})
        ET.SubElement(fix, "child", {"link": roots[robot.name]})
        ET.SubElement(
            fix,
            "origin",
            {
                "xyz": " ".join(repr(v) for v in robot.xyz),
                "rpy": " ".join(repr(v) for v in robot.rpy),
            },
        )
        meshes[robot.name] = sorted(set(found))
    return MergedUrdf(
        xml=ET.tostring(out, encoding="unicode"),
        meshes=meshes,
        roots=roots,
        urdf_hashes=hashes,
        mimic=mimics,
    )


def _visual_meshes_exist(visual: ET.Element, base_dir: Path) -> bool:
    """Resolve the mesh paths of one ``<visual>`` in place; False if one of them is missing."""
    for mesh in visual.iter("mesh"):
        path = resolve_path(mesh.get("filename", ""), base_dir)
        if not path.is_file():
            return False
        mesh.set("filename", str(path))
    return True


def srdf_disabled_pairs(path: Path, robot: str) -> set[frozenset[str]]:
    """Link pairs (prefixed) whose collisions the SRDF disables."""
    if not path.is_file():
        raise SceneError(f"SRDF not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SceneError(f"invalid SRDF XML in {path}: {exc}") from None
    pairs = set()
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if a and b:
            pairs.add(frozenset((prefixed(robot, a), prefixed(robot, b))))
    return pairs


def rpy_to_matrix(rpy: tuple[float, float, float]):
    import numpy as np

    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx
