"""Merge several URDFs into one model: prefixed names, world placements, absolute mesh paths."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.paths import resolve_path
from multiarm_sca.scene.spec import SceneSpec

SEP = "/"
WORLD = "world"


def prefixed(robot: str, name: str) -> str:
    return f"{robot}{SEP}{name}"


def _name(el: ET.Element | None, attr: str, where: Path) -> str:
    value = el.get(attr) if el is not None else None
    if not value:
        raise SceneError(f"{where}: malformed URDF element (missing '{attr}')")
    return value


def _parse(path: Path) -> ET.Element:
    if not path.is_file():
        raise SceneError(f"URDF not found: {path}")
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SceneError(f"invalid URDF XML in {path}: {exc}") from None


def merge_urdfs(spec: SceneSpec) -> tuple[str, dict[str, list[Path]], dict[str, str]]:
    """Build the XML of one URDF holding every robot of ``spec``.

    Every link, joint and material name is prefixed with ``<robot>/``; each robot's root link
    hangs from a common ``world`` link by a fixed joint at its placement. Visual elements are
    kept for the viewer (``pin.GeometryType.VISUAL``) when their meshes exist, dropped when
    not; only the collision meshes are checked and returned (they identify the scene).

    Returns:
        (xml, collision meshes per robot, root link per robot (prefixed)).
    """
    out = ET.Element("robot", {"name": spec.name})
    ET.SubElement(out, "link", {"name": WORLD})
    meshes: dict[str, list[Path]] = {}
    roots: dict[str, str] = {}
    for robot in spec.robots:
        root = _parse(robot.urdf)
        base_dir = robot.urdf.parent
        links = root.findall("link")
        joints = root.findall("joint")
        children = {_name(j.find("child"), "link", robot.urdf) for j in joints}
        root_links = [_name(lk, "name", robot.urdf) for lk in links]
        root_links = [name for name in root_links if name not in children]
        if len(root_links) != 1:
            raise SceneError(f"{robot.urdf}: expected one root link, found {root_links}")
        roots[robot.name] = prefixed(robot.name, root_links[0])
        for mat in root.findall("material"):
            mat.set("name", prefixed(robot.name, _name(mat, "name", robot.urdf)))
            out.append(mat)
        found: list[Path] = []
        for lk in links:
            new = ET.SubElement(
                out, "link", {"name": prefixed(robot.name, _name(lk, "name", robot.urdf))}
            )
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
                    path = resolve_path(mesh.get("filename", ""), base_dir)
                    if not path.is_file():
                        raise SceneError(f"mesh not found: {path} (referenced by {robot.urdf})")
                    mesh.set("filename", str(path))
                    found.append(path)
        for jt in joints:
            jt.set("name", prefixed(robot.name, _name(jt, "name", robot.urdf)))
            for tag in ("parent", "child"):
                el = jt.find(tag)
                link = _name(el, "link", robot.urdf)
                assert el is not None
                el.set("link", prefixed(robot.name, link))
            mimic = jt.find("mimic")
            if mimic is not None:
                mimic.set("joint", prefixed(robot.name, _name(mimic, "joint", robot.urdf)))
            out.append(jt)
        fix = ET.SubElement(
            out, "joint", {"name": prefixed(robot.name, "world_joint"), "type": "fixed"}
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
    return ET.tostring(out, encoding="unicode"), meshes, roots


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
