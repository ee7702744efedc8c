"""Sphinx configuration: the Markdown pages of docs/ (MyST) and the API reference generated from
the docstrings (autodoc, Google-style sections through napoleon).

``make docs`` builds it into ``docs/_build/html`` with ``-W --keep-going -n``: every warning,
an unresolved cross-reference among them, fails the build (``tests/test_docs.py`` runs the same
build). Each page of ``docs/api/`` holds one ``{modules}`` directive (defined below) that
documents a package and every module under it, so a new module appears without editing a page.

The docstrings are written to read as plain text (``help()``): ``|x|`` is an absolute value, a
fenced ``` block is code, an attribute's ``#:`` comment is prose. :func:`plain_docstring` makes
reStructuredText read them so.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
import re
import sys
from pathlib import Path
from typing import ClassVar

from docutils import nodes
from docutils.parsers.rst import directives
from sphinx.util.docutils import SphinxDirective

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT / "src"))

import multiarm_sca  # noqa: E402

project = "multiarm-sca"
release = version = multiarm_sca.__version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "myst_parser"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
html_theme = "alabaster"
myst_heading_anchors = 3

# every cross-reference must resolve (sphinx-build -n)
nitpicky = True
# other libraries' types in signatures: their documentation is not part of this build (no
# network to fetch inventories), so references into these packages, and qualified references
# into the standard library (``pathlib.Path``), are not checked
EXTERNAL = (
    "numpy",
    "np",
    "pinocchio",
    "pin",
    "coal",
    "proxsuite",
    "scipy",
    "sklearn",
    "zarr",
    "matplotlib",
    "mujoco",
    "pink",
    "viser",
    "trimesh",
)
STDLIB = tuple(sorted(sys.stdlib_module_names))
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(EXTERNAL)})(\..+)?"),
    (r"py:.*", rf"({'|'.join(STDLIB)})\..+"),
    # private names (a leading underscore) are not part of the reference
    (r"py:.*", r"(.+\.)?_[A-Za-z]\w*"),
]
nitpick_ignore = [
    ("py:class", "Path"),
]

autodoc_member_order = "bysource"
# type hints in the signatures (``description`` makes every type a field whose reference
# Sphinx looks up by a scan of all objects: several times slower)
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
# signatures from the code; a dataclass without a docstring has its signature as ``__doc__``,
# dropped in before_napoleon
autodoc_docstring_signature = False
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
# a class's ``Attributes:`` section as a field list: the attributes themselves are documented as
# members (``undoc-members``), once
napoleon_use_ivar = True

#: modules that are not part of the reference: ``python -m multiarm_sca`` runs the CLI when
#: imported
SKIP = {"multiarm_sca.__main__"}


def package_modules(name: str) -> list[str]:
    """``name`` and every module under it (sorted), without those in :data:`SKIP`."""
    pkg = importlib.import_module(name)
    found = [name]
    if hasattr(pkg, "__path__"):
        found += sorted(m.name for m in pkgutil.walk_packages(pkg.__path__, name + "."))
    return [m for m in found if m not in SKIP]


class ModulesDirective(SphinxDirective):
    """``{modules} PACKAGE``: a section for the package and one for each module under it;
    ``{modules} MODULE ...`` with ``:flat:``: a section for each named module alone. Each shows
    the module's docstring and the members it defines: what a package re-exports is documented
    in its own module, and references to the re-exported name reach it through
    :func:`resolve_reexport`."""

    required_arguments = 1
    optional_arguments = 20  # with :flat:
    option_spec: ClassVar = {"flat": directives.flag}

    def run(self) -> list[nodes.Node]:
        flat = "flat" in self.options
        names = self.arguments if flat else package_modules(self.arguments[0])
        text = []
        for name in names:
            text += [f"## {name}", "", "```{eval-rst}", f".. automodule:: {name}"]
            text += ["   :members:", "   :undoc-members:", "   :ignore-module-all:", "```", ""]
        return self.parse_text_to_nodes("\n".join(text), allow_section_headings=True)


# ---------------------------------------------------------------- docstrings as plain text
_FENCE = re.compile(r"^(\s*)```\s*([\w+-]*)\s*$")
_INLINE_LITERAL = re.compile(r"``.+?``")


def _escape_bars(line: str) -> str:
    """``|`` outside inline literals escaped: an absolute value, not a substitution."""
    out, last = [], 0
    for m in _INLINE_LITERAL.finditer(line):
        out += [line[last : m.start()].replace("|", r"\|"), m.group()]
        last = m.end()
    out.append(line[last:].replace("|", r"\|"))
    return "".join(out)


_ATTRIBUTES = re.compile(r"^(\s*)Attributes:\s*$")
_NAMES = re.compile(r"^(\s*)(\w+(?:, \w+)+):(.*)$")


def split_attribute_names(lines: list[str]) -> list[str]:
    """``lower, upper: text`` in an ``Attributes:`` section becomes one entry per name, as
    napoleon does for ``Args:`` (each name a documented attribute)."""
    result: list[str] = []
    section: int | None = None  # indentation of the section's entries
    i = 0
    while i < len(lines):
        line = lines[i]
        indent = len(line) - len(line.lstrip())
        if section is not None and line.strip() and indent < section:
            section = None
        header = _ATTRIBUTES.match(line)
        if header:
            section = len(header.group(1)) + 1
            result.append(line)
            i += 1
            continue
        m = _NAMES.match(line) if section is not None else None
        if not m:
            result.append(line)
            i += 1
            continue
        body = [m.group(3)]
        i += 1
        while i < len(lines) and (
            not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > indent
        ):
            body.append(lines[i])
            i += 1
        while body and not body[-1].strip():
            body.pop()
        for name in m.group(2).split(", "):
            result += [f"{m.group(1)}{name}:{body[0]}", *body[1:]]
    return result


def plain_docstring(lines: list[str]) -> list[str]:
    """Fenced code blocks become ``code-block`` directives, and ``|`` outside code is escaped;
    indented literal blocks (after ``::``) and doctest lines are left as they are."""
    lines = split_attribute_names(lines)
    result: list[str] = []
    fence: str | None = None  # indentation of the open fence
    literal: int | None = None  # indentation of the paragraph that opened a literal block
    for line in lines:
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        m = _FENCE.match(line)
        if fence is not None:
            if m and m.group(1) == fence:
                fence = None
                result.append("")
            else:
                result.append(f"{fence}   {line[len(fence) :]}" if stripped else "")
            continue
        if m:
            fence = m.group(1)
            result += [f"{fence}.. code-block:: {m.group(2) or 'text'}", ""]
            continue
        if literal is not None and stripped and indent <= literal:
            literal = None
        if literal is not None or stripped.startswith(">>>"):
            result.append(line)
            continue
        result.append(_escape_bars(line))
        if stripped.endswith("::"):
            literal = indent
    return result


#: napoleon reads the first line of an attribute's or property's docstring as ``type: text``;
#: ours are prose ("default activation distance [m]: ..."), kept as written
_PROSE_KINDS = ("attribute", "data", "property")
_kept: dict[tuple[str, str], list[str]] = {}


def before_napoleon(app, what, name, obj, options, lines) -> None:
    if (
        what == "class"
        and dataclasses.is_dataclass(obj)
        and "".join(lines).startswith(f"{obj.__name__}(")
    ):
        lines[:] = []  # the generated ``Name(field: type, ...)``: the signature says it
    lines[:] = plain_docstring(lines)
    if what in _PROSE_KINDS:
        _kept[(what, name)] = list(lines)


def after_napoleon(app, what, name, obj, options, lines) -> None:
    if what in _PROSE_KINDS:
        lines[:] = _kept.pop((what, name), lines)


def factory_defaults(app, what, name, obj, options, signature, return_annotation):
    """A dataclass field's ``default_factory`` shows as ``=<factory>``, which no signature parser
    reads (the arguments are then split at every comma): the factory's call instead
    (``dict()``), ``...`` for an anonymous one."""
    if not signature or "<factory>" not in signature or not dataclasses.is_dataclass(obj):
        return None
    for f in dataclasses.fields(obj):
        if f.default_factory is dataclasses.MISSING:
            continue
        call = getattr(f.default_factory, "__name__", "")
        call = f"{call}()" if call.isidentifier() else "..."
        signature = re.sub(rf"(\b{f.name}: [^=]*=)<factory>", rf"\g<1>{call}", signature, count=1)
    return signature.replace("<factory>", "..."), return_annotation


def skip_foreign_members(app, what, name, obj, skip, options):
    """Methods a library attaches to our classes (scikit-learn's ``set_*_request``) belong to
    that library's documentation."""
    module = getattr(obj, "__module__", None)
    if (
        what == "class"
        and callable(obj)
        and not isinstance(obj, type)
        and isinstance(module, str)
        and not module.startswith("multiarm_sca")
    ):
        return True
    return None


# ---------------------------------------------------------------- references
def resolve_reexport(app, env, node, contnode):
    """A reference to a name a package re-exports (``multiarm_sca.runtime.load_model``)
    resolves to where that object is documented (``multiarm_sca.runtime.gamma.load_model``);
    an unqualified name (``Scene.arm_pair``) to the one documented object it names. Anything
    else that does not resolve stays a warning."""
    if node.get("refdomain") != "py":
        return None
    domain = env.domains["py"]
    target = node.get("reftarget", "")
    home = _documented_home(target if target.startswith("multiarm_sca.") else "")
    if home is None:
        home = _unique_suffix_match(domain, target)
    if home is None or home == target:
        return None
    node = node.deepcopy()
    node["reftarget"] = home
    return domain.resolve_xref(
        env, node["refdoc"], app.builder, node["reftype"], home, node, contnode
    )


def _documented_home(target: str) -> str | None:
    """``module.qualname`` of the object ``target`` names, if it is importable."""
    parts = target.split(".")
    for split in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for attr in parts[split:]:
            obj = getattr(obj, attr, None)
            if obj is None:
                return None
        home, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
        return f"{home}.{qual}" if home and qual else None
    return None


#: what an unqualified single name may name in another module (a bare ``state`` or ``name``
#: is a member of the class whose docstring holds it, never that of another class)
_TOP_LEVEL = {"class", "exception", "function", "data", "module"}


def _unique_suffix_match(domain, target: str) -> str | None:
    """The one documented object whose name ends with ``target`` (``Scene.arm_pair``; a single
    name only if it is a class, exception, function or module-level name)."""
    name = target.lstrip(".~")
    top = name.split(".")[0]
    if not name or top == "multiarm_sca" or top in EXTERNAL or (top in STDLIB and "." in name):
        return None
    index = _suffix_index(domain)
    found = [
        full
        for full, objtype in index.get(name.rsplit(".", 1)[-1], ())
        if full.endswith("." + name) and ("." in name or objtype in _TOP_LEVEL)
    ]
    return found[0] if len(found) == 1 else None


_index: dict[int, dict[str, list[tuple[str, str]]]] = {}


def _suffix_index(domain) -> dict[str, list[tuple[str, str]]]:
    """Documented objects by their last name (built once the objects are all known)."""
    key = len(domain.objects)
    if key not in _index:
        _index.clear()
        by_name: dict[str, list[tuple[str, str]]] = {}
        for full, entry in domain.objects.items():
            if not entry.aliased:
                by_name.setdefault(full.rsplit(".", 1)[-1], []).append((full, entry.objtype))
        _index[key] = by_name
    return _index[key]


# ---------------------------------------------------------------- links to repository files
_MD_LINK = re.compile(r"\[([^\]]+)\]\((\.\./[^)\s#]+)(#[^)\s]*)?\)")


def link_repository_files(app, docname, source) -> None:
    """A Markdown link from a page to a file of the repository outside docs/ (``../cpp/
    README.md``) becomes a download of that file, checked to exist (a missing one keeps the link,
    which then fails the build)."""
    page = DOCS / docname

    def replace(m: re.Match) -> str:
        path = (page.parent / m.group(2)).resolve()
        if not path.is_file() or DOCS in path.parents:
            return m.group(0)
        text = m.group(1).replace("`", "")
        return f"{{download}}`{text} <{m.group(2)}>`"

    source[0] = _MD_LINK.sub(replace, source[0])


def setup(app):
    app.add_directive("modules", ModulesDirective)
    app.connect("autodoc-process-docstring", before_napoleon, priority=400)
    app.connect("autodoc-process-docstring", after_napoleon, priority=600)
    app.connect("autodoc-process-signature", factory_defaults)
    app.connect("autodoc-skip-member", skip_foreign_members)
    app.connect("missing-reference", resolve_reexport)
    app.connect("source-read", link_repository_files)
    return {"parallel_read_safe": True}
