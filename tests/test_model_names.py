"""One resolver of model arguments (a file, else a shipped name) behind every reader and
command, and no import circle among the runtime's modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import multiarm_sca.runtime
from multiarm_sca.cli import main
from multiarm_sca.runtime import ModelFormatError, read_any_model_file, read_model_file
from multiarm_sca.runtime.model_file import read_arrays
from multiarm_sca.runtime.model_names import resolve_model_path
from multiarm_sca.runtime.shipped import shipped_model_names, shipped_model_path


def test_a_shipped_name_resolves_to_its_file_and_every_reader_takes_it():
    path = resolve_model_path("panda-pair")
    assert path == shipped_model_path("panda-pair") and path.is_file()
    assert resolve_model_path(path) == path
    assert read_model_file("panda-pair").arms == read_model_file(path).arms
    assert (
        read_any_model_file("baxter").scene_fingerprint
        == read_model_file("baxter").scene_fingerprint
    )
    assert set(read_arrays("panda-trio-a-b")) == set(
        read_arrays(shipped_model_path("panda-trio-a-b"))
    )


def test_an_existing_file_wins_over_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("panda-pair").write_text("not an archive")
    assert resolve_model_path("panda-pair") == Path("panda-pair")
    with pytest.raises(ModelFormatError, match=r"not an \.npz archive"):
        read_model_file("panda-pair")


def test_a_wrong_name_lists_the_shipped_names():
    with pytest.raises(ModelFormatError) as err:
        resolve_model_path("panda-pairs")
    text = str(err.value)
    assert "not a file, nor the name of a shipped model" in text
    assert all(name in text for name in shipped_model_names())
    with pytest.raises(ModelFormatError, match="no such file"):
        resolve_model_path("models/absent.npz")
    with pytest.raises(ModelFormatError, match="its pairs are panda-trio-a-b"):
        resolve_model_path("panda-trio")


def test_simulate_takes_a_shipped_name(capsys):
    argv = ["simulate", "--model", "panda-pair", "--scenario", "swap", "--episodes", "1"]
    assert main([*argv, "--duration", "0.2", "--jobs", "1", "--clearance-every", "50"]) == 0
    assert "swap" in capsys.readouterr().out
    assert main(["simulate", "--model", "panda-pairs", "--episodes", "1"]) == 1
    err = capsys.readouterr().err
    assert "--model panda-pairs: not a file, nor the name of a shipped model" in err
    assert "panda-trio-a-b" in err


def test_bench_and_evaluate_take_a_shipped_name(capsys):
    argv = ["bench", "--model", "panda-pair", "--steps", "100", "--peer-repeats", "0"]
    assert main(argv) == 0
    assert main(["evaluate", "--model", "pand-pair", "--dataset", "absent.zarr"]) == 1
    assert "nor the name of a shipped model" in capsys.readouterr().err


def _runtime_imports() -> dict[str, set[str]]:
    """Module -> the runtime modules it imports (at the top or inside a function)."""
    root = Path(multiarm_sca.runtime.__file__).parent
    prefix = "multiarm_sca.runtime"
    names = {p.stem for p in root.glob("*.py") if p.stem != "__init__"}
    graph: dict[str, set[str]] = {}
    for name in names:
        out = set()
        for node in ast.walk(ast.parse((root / f"{name}.py").read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for t in targets:
                if t.startswith(prefix + ".") and t[len(prefix) + 1 :] in names:
                    out.add(t[len(prefix) + 1 :])
        graph[name] = out - {name}
    return graph


def test_the_runtime_modules_import_each_other_without_circles():
    graph = _runtime_imports()
    assert "gamma" in graph["shipped"] and "model_names" in graph["gamma"]  # the graph is read
    state: dict[str, int] = {}
    circles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                circles.append([*path[path.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert circles == []
