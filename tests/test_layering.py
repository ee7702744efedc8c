"""The layer rules of docs/design.md ("Layers"), each checked here.

Statically, from the sources parsed with ``ast`` (every ``import`` statement counts: at module
level, inside a function, under ``if TYPE_CHECKING:``):

- each module belongs to a layer, and imports of the package only its own layer and those
  :data:`MAY_IMPORT` names for it (the table of design.md, compared with it below);
- the runtime imports no package but numpy, pinocchio, coal, proxsuite and the compiled
  ``multiarm_sca_native``, even lazily; the modules it imports (the scene, the shared modules)
  import at module level only numpy, pinocchio and coal, and these are installed by the
  package's own dependencies (``pip install multiarm-sca``);
- no import circle between modules of the package, except the :data:`KNOWN_CIRCLES`.

Dynamically: a fresh interpreter imports ``multiarm_sca.runtime``, loads a model file and steps
a controller, then ``sys.modules`` holds none of the packages the runtime must not import.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from pathlib import Path

import pytest

import multiarm_sca
import multiarm_sca.runtime

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(multiarm_sca.__file__).resolve().parent
NAME = "multiarm_sca"

# ---------------------------------------------------------------- the rules
#: the layer of a top-level module (a module of a subpackage is in the layer of that name)
TOP_LEVEL = {
    "multiarm_sca": "shared",
    "multiarm_sca.errors": "shared",
    "multiarm_sca.files": "shared",
    "multiarm_sca.outputs": "shared",
    "multiarm_sca.progress": "shared",
    "multiarm_sca.cli": "cli",
    "multiarm_sca.demo": "entry",
    "multiarm_sca.__main__": "entry",
}
#: what each layer may import of the package beside its own modules: layers, or single modules
#: (``scene.errors``). The same table is in docs/design.md.
MAY_IMPORT: dict[str, tuple[str, ...]] = {
    "scene": (),
    "shared": ("scene.errors",),
    "sampling": ("scene", "shared"),
    "runtime": ("scene", "shared"),
    "learning": ("scene", "sampling", "runtime", "shared"),
    "adapters": ("scene", "runtime", "shared"),
    "sim": ("scene", "sampling", "learning", "runtime", "adapters", "shared"),
    "bench": ("scene", "sampling", "learning", "runtime", "adapters", "sim", "shared"),
    "viz": ("scene", "sampling", "learning", "runtime", "adapters", "sim", "shared"),
    "commands": (
        *("scene", "sampling", "learning", "runtime", "adapters"),
        *("sim", "bench", "viz", "shared"),
    ),
    "cli": ("commands", "scene", "shared"),
    "entry": ("cli", "commands", "scene", "shared"),
}

FORBIDDEN = ("sklearn", "zarr", "joblib", "dask", "matplotlib", "scipy", "fcl", "mujoco", "mink")
FORBIDDEN_PROJECT = ("multiarm_sca.sampling", "multiarm_sca.learning", "multiarm_sca.sim")
# multiarm_sca_native: the project's own optional compiled evaluator (cpp/); coal: shipped
# with pinocchio (the exact near field)
ALLOWED_THIRD_PARTY = {"numpy", "pinocchio", "proxsuite", "coal", "multiarm_sca_native"}
#: what the modules the runtime imports (scene, shared) may import at module level
RUNTIME_IMPORTS_AT_LOAD = {"numpy", "pinocchio", "coal"}

#: import circles still to be broken; each must still exist (a broken one is taken off
#: this list), and no other may appear
KNOWN_CIRCLES: list[set[str]] = []


# ---------------------------------------------------------------- the import graph
@dataclass(frozen=True)
class Import:
    source: str  # the importing module
    target: str  # the imported module (of the package: resolved to a module that exists)
    line: int
    where: str  # "module", "function" or "type-checking"

    def __str__(self) -> str:
        return f"{self.source}:{self.line} imports {self.target} ({self.where})"


def module_files(package_dir: Path, name: str) -> dict[str, Path]:
    """Every module of the package at ``package_dir`` (named ``name``) and its file."""
    found = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = [name, *path.relative_to(package_dir).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports_of(nodes, where: str = "module"):
    """(node, where) for every import statement among ``nodes`` and under them."""
    for node in nodes:
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node, where
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            yield from _imports_of(ast.iter_child_nodes(node), "function")
        elif isinstance(node, ast.If) and _is_type_checking(node.test):
            yield from _imports_of(node.body, "type-checking" if where == "module" else where)
            yield from _imports_of(node.orelse, where)
        else:
            yield from _imports_of(ast.iter_child_nodes(node), where)


def parse_imports(module: str, path: Path, modules: set[str]) -> tuple[list[Import], list]:
    """The imports of the package in ``module`` (its file ``path``), resolved against
    ``modules``, and the top-level names of the other packages it imports, as
    (name, line, where)."""
    is_package = path.name == "__init__.py"
    package = module.split(".")[0]
    ours, others = [], []
    for node, where in _imports_of(ast.parse(path.read_text(), str(path)).body):
        if isinstance(node, ast.Import):
            targets = [(a.name, None) for a in node.names]
        else:
            base = node.module or ""
            if node.level:  # relative: from the module's package, one level up per extra dot
                parts = module.split(".")[: len(module.split(".")) - (not is_package)]
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            targets = [(base, a.name) for a in node.names]
        for target, member in targets:
            top = target.split(".")[0]
            if top != package:
                others.append((top, node.lineno, where))
                continue
            if member is not None and f"{target}.{member}" in modules:
                target = f"{target}.{member}"  # from package import module
            ours.append(Import(module, target, node.lineno, where))
    return ours, others


@cache
def package_graph() -> tuple[dict[str, list[Import]], dict[str, list]]:
    files = module_files(PACKAGE, NAME)
    ours, others = {}, {}
    for module, path in files.items():
        ours[module], others[module] = parse_imports(module, path, set(files))
    return ours, others


def layer_of(module: str) -> str | None:
    if module in TOP_LEVEL:
        return TOP_LEVEL[module]
    parts = module.split(".")
    if len(parts) > 2 or (len(parts) == 2 and (PACKAGE / parts[1]).is_dir()):
        return parts[1]
    return None


def allowed(source: str, target: str) -> bool:
    """May ``source`` import ``target`` (both modules of the package)?"""
    layer, target_layer = layer_of(source), layer_of(target)
    if layer == target_layer:
        return True
    rel = target.removeprefix(NAME + ".")
    for entry in MAY_IMPORT[layer]:
        if "." in entry:  # one module (or package) of another layer
            if rel == entry or rel.startswith(entry + "."):
                return True
        elif entry == target_layer:
            return True
    return False


def circles(graph: dict[str, list[str]]) -> list[set[str]]:
    """The import circles of ``graph`` (module -> imported modules): its strongly connected
    components with more than one module, or a module that imports itself (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                found.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _describe(component: set[str], imports: dict[str, list[Import]]) -> str:
    edges = [str(i) for m in sorted(component) for i in imports[m] if i.target in component]
    return "; ".join(edges)


# ---------------------------------------------------------------- the checker's own tests
def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / "pkg" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


def test_the_parser_sees_every_kind_of_import(tmp_path):
    pkg = _write(
        tmp_path,
        {
            "__init__.py": "",
            "a/__init__.py": "from pkg.a.x import f\n",
            "a/x.py": (
                "from typing import TYPE_CHECKING\nimport numpy\n"
                "if TYPE_CHECKING:\n    from pkg.b import y\n"
                "def f():\n    from . import z\n    import scipy.linalg\n"
                "class C:\n    from ..b.y import g\n"
            ),
            "a/z.py": "",
            "b/__init__.py": "",
            "b/y.py": "from pkg import a\n",
        },
    )
    files = module_files(pkg, "pkg")
    ours, others = parse_imports("pkg.a.x", files["pkg.a.x"], set(files))
    assert {(i.target, i.where) for i in ours} == {
        ("pkg.b.y", "type-checking"),
        ("pkg.a.z", "function"),
        ("pkg.b.y", "module"),
    }
    assert {(name, where) for name, _, where in others} == {
        ("typing", "module"),
        ("numpy", "module"),
        ("scipy", "function"),
    }
    ours, _ = parse_imports("pkg.a", files["pkg.a"], set(files))
    assert [i.target for i in ours] == ["pkg.a.x"]
    ours, _ = parse_imports("pkg.b.y", files["pkg.b.y"], set(files))
    assert [i.target for i in ours] == ["pkg.a"]  # from package import name: its __init__


def test_the_circle_finder_finds_circles_and_only_them():
    graph = {"a": ["b"], "b": ["c"], "c": ["a", "d"], "d": ["e"], "e": [], "f": ["f"]}
    assert sorted(map(sorted, circles(graph))) == [["a", "b", "c"], ["f"]]
    assert circles({"a": ["b"], "b": ["c"], "c": []}) == []


def test_the_layer_rule_refuses_an_import_upwards():
    assert allowed("multiarm_sca.runtime.gamma", "multiarm_sca.scene.scene")
    assert allowed("multiarm_sca.runtime.gamma", "multiarm_sca.runtime.shipped")
    assert not allowed("multiarm_sca.runtime.gamma", "multiarm_sca.learning.export")
    assert not allowed("multiarm_sca.scene.scene", "multiarm_sca.errors")
    assert allowed("multiarm_sca.files", "multiarm_sca.scene.errors")
    assert not allowed("multiarm_sca.files", "multiarm_sca.scene.scene")
    assert not allowed("multiarm_sca.commands.pipeline", "multiarm_sca.cli")
    assert allowed("multiarm_sca.cli", "multiarm_sca.commands.program")


# ---------------------------------------------------------------- the package
def test_every_module_is_in_a_layer_of_the_table():
    imports, _ = package_graph()
    assert len(imports) > 100  # the package was found
    unplaced = [m for m in imports if layer_of(m) not in MAY_IMPORT]
    assert unplaced == [], "add them to TOP_LEVEL and to the table of docs/design.md"


@pytest.mark.parametrize("layer", sorted(MAY_IMPORT))
def test_each_layer_imports_only_what_the_table_allows(layer):
    imports, _ = package_graph()
    mine = [m for m in imports if layer_of(m) == layer]
    assert mine, f"no module in layer {layer}"
    offenders = [str(i) for m in mine for i in imports[m] if not allowed(m, i.target)]
    assert offenders == []


def test_no_import_circle_but_the_known_ones():
    imports, _ = package_graph()
    graph = {m: sorted({i.target for i in found}) for m, found in imports.items()}
    found = circles(graph)
    new = [_describe(c, imports) for c in found if c not in KNOWN_CIRCLES]
    assert new == [], "import circles"
    gone = [sorted(c) for c in KNOWN_CIRCLES if c not in found]
    assert gone == [], "these circles are broken: remove them from KNOWN_CIRCLES"


def test_the_design_notes_state_the_same_table():
    text = (ROOT / "docs" / "design.md").read_text()
    rows = re.findall(r"^\| `(\w+)`[^|]*\| ([^|]*)\|", text, flags=re.MULTILINE)
    stated = {layer: tuple(re.findall(r"`([\w.]+)`", allowed_text)) for layer, allowed_text in rows}
    assert stated == MAY_IMPORT
    for layer, modules in {
        "shared": [m for m, lay in TOP_LEVEL.items() if lay == "shared"],
        "entry": [m for m, lay in TOP_LEVEL.items() if lay == "entry"],
    }.items():
        row = next(line for line in text.splitlines() if line.startswith(f"| `{layer}`"))
        for module in modules:
            file = "__init__.py" if module == NAME else module.split(".")[-1] + ".py"
            assert file in row, f"design.md's row of {layer} names {file}"


def test_importing_and_stepping_the_runtime_loads_no_forbidden_module():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120, check=True
    )
    modules = json.loads(out.stdout.strip().splitlines()[-1])
    bad = [m for m in modules if _top(m) in FORBIDDEN or m.startswith(FORBIDDEN_PROJECT)]
    assert bad == []
    assert "multiarm_sca.runtime.controller" in modules and "proxsuite" in modules


def test_runtime_sources_import_only_allowed_packages():
    root = Path(multiarm_sca.runtime.__file__).parent
    stdlib = set(sys.stdlib_module_names)
    offenders = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = _top(name)
                if name.startswith(FORBIDDEN_PROJECT) or (
                    top not in stdlib and top not in ALLOWED_THIRD_PARTY and top != "multiarm_sca"
                ):
                    offenders.append(f"{path.relative_to(root)}: {name}")
    assert offenders == []


def test_what_the_runtime_imports_loads_only_runtime_dependencies():
    """The scene and the shared modules import other packages (xacro, matplotlib, tqdm) only
    inside the function that needs them."""
    _, others = package_graph()
    stdlib = set(sys.stdlib_module_names)
    offenders = [
        f"{m}:{line} imports {name}"
        for m, found in others.items()
        if layer_of(m) in ("scene", "shared")
        for name, line, where in found
        if where == "module" and name not in stdlib and name not in RUNTIME_IMPORTS_AT_LOAD
    ]
    assert offenders == []


def test_the_runtime_dependencies_are_the_package_dependencies():
    """``pip install multiarm-sca`` (no extra) installs every package the runtime imports."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    declared = {_dist(r) for r in meta["project"]["dependencies"]}
    installed_with = set(declared)
    for dist in declared:
        installed_with |= {_dist(r) for r in metadata.requires(dist) or [] if "extra" not in r}
    needed = (ALLOWED_THIRD_PARTY | RUNTIME_IMPORTS_AT_LOAD) - {"multiarm_sca_native"}
    missing = [n for n in sorted(needed) if not any(_provides(d, n) for d in installed_with)]
    assert missing == [], f"not installed by the dependencies {sorted(declared)}"


def _provides(dist: str, name: str) -> bool:
    """Does the installed distribution ``dist`` hold the importable package ``name``? (Read from
    its file list: the cmeel wheels of pinocchio and coal install under a prefix of their own.)"""
    try:
        files = metadata.files(dist) or []
    except metadata.PackageNotFoundError:
        return False
    return any(
        (f.name == "__init__.py" and f.parent.name == name)
        or (f.name.split(".")[0] == name and f.suffix in (".py", ".so", ".pyd"))
        for f in files
    )


def _dist(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[(]", requirement.strip(), maxsplit=1)[0].lower().replace("_", "-")


def _top(name: str) -> str:
    return name.split(".", 1)[0]


SCRIPT = """
import json, sys, tempfile
import numpy as np
from multiarm_sca.scene import load_scene
from multiarm_sca.runtime import (
    GammaModel, ModelFile, SelfCollisionController, load_model, save_model,
)
scene = load_scene("panda-pair")
rng = np.random.default_rng(0)
Q = rng.uniform(scene.lower, scene.upper, size=(50, scene.n_active))
cols = scene.feature_columns(["left", "right"])
F = scene.features(Q)[:, cols]
mf = ModelFile(
    support_vectors=F, coef=rng.normal(size=50), rbf_gamma=0.5, bias=1.0, offset=0.0,
    feature_mean=np.zeros(len(cols)), feature_scale=np.ones(len(cols)), feature_columns=cols,
    arms=("left", "right"), scene_fingerprint=scene.fingerprint,
    metadata={"feature_spec": scene.feature_spec()},
)
with tempfile.TemporaryDirectory() as tmp:
    model = load_model(save_model(tmp + "/m.npz", mf), scene)
ctrl = SelfCollisionController(scene, [model])
res = ctrl.step(scene.home, np.zeros((2, 3)))
assert res.status in ("solved", "fallback", "zero")
print(json.dumps(sorted(sys.modules)))
"""
