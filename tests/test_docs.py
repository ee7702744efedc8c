"""The documentation builds without a warning: the pages of docs/ and the API reference of every
module (``make docs`` is the same build with the HTML written). A broken cross-reference, in a
page or a docstring, is a warning (``-n``), and so is a docstring that reStructuredText cannot
read. Deselect with ``-m 'not docs'``."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")

pytestmark = pytest.mark.docs

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _build(source: Path, out: Path) -> subprocess.CompletedProcess:
    # the dummy builder reads every page and resolves every reference, without writing HTML
    cmd = [sys.executable, "-m", "sphinx", "-b", "dummy", "-W", "--keep-going", "-n", "-q"]
    return subprocess.run(
        [*cmd, "-d", str(out / "doctrees"), str(source), str(out / "dummy")],
        capture_output=True,
        text=True,
        timeout=600,
    )


def _conf():
    spec = importlib.util.spec_from_file_location("docs_conf", DOCS / "conf.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_documentation_builds_without_a_warning(tmp_path):
    res = _build(DOCS, tmp_path)
    assert res.returncode == 0, res.stderr
    assert "WARNING" not in res.stderr and "ERROR" not in res.stderr, res.stderr


def test_a_broken_reference_fails_the_build(tmp_path):
    """The same configuration on a page that names a function that does not exist."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "conf.py").write_text(
        f"import sys\nsys.path.insert(0, {str(DOCS)!r})\nfrom conf import *  # noqa\n"
    )
    (src / "index.md").write_text(
        "# Page\n\n{py:func}`multiarm_sca.runtime.no_such_function`, "
        "{py:class}`multiarm_sca.runtime.ControllerError`\n\n"
        "```{modules} multiarm_sca.scene.errors multiarm_sca.runtime.errors\n:flat:\n```\n"
    )
    res = _build(src, tmp_path / "out")
    assert res.returncode != 0
    warnings = [line for line in res.stderr.splitlines() if "WARNING" in line]
    # one warning: the re-exported name reaches the class in its module
    assert len(warnings) == 1 and "multiarm_sca.runtime.no_such_function" in warnings[0], warnings


def test_docstrings_are_read_as_plain_text():
    conf = _conf()
    lines = [
        "Norm |x| of ``a|b``::",
        "",
        "    |literal|",
        "",
        "```python",
        "y = f(x)  # |x|",
        "```",
        ">>> abs(-1) | 0",
        "Attributes:",
        "    lower, upper: the limits [rad].",
        "        Second line.",
        "    n: count.",
    ]
    assert conf.plain_docstring(lines) == [
        r"Norm \|x\| of ``a|b``::",
        "",
        "    |literal|",
        "",
        ".. code-block:: python",
        "",
        "   y = f(x)  # |x|",
        "",
        ">>> abs(-1) | 0",
        "Attributes:",
        "    lower: the limits [rad].",
        "        Second line.",
        "    upper: the limits [rad].",
        "        Second line.",
        "    n: count.",
    ]
