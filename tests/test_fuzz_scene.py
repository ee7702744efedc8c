"""Fuzz of the scene-file reader: whatever a file holds, reading it gives a spec or a
:class:`SceneError`, never another exception.

Three sources of files: random bytes; the text of a shipped scene with random bytes changed;
TOML documents built from :data:`~multiarm_sca.scene.spec.SCHEMA` (every table, valid
values) and then mutated (a key misspelt, deleted or added, a value replaced by any TOML
value: NaN, ±inf, 1e300, strings, booleans, arrays, tables, dates). 300 examples of each in
the normal run; ``pytest -m slow`` (or ``MULTIARM_SCA_FUZZ_EXAMPLES=N``) runs 10 000 of each.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from multiarm_sca.scene import SceneError
from multiarm_sca.scene.spec import SCHEMA, read_scene_file, spec_from_dict

PANDA = Path(__file__).resolve().parents[1] / "src/multiarm_sca/scene/scenes/panda-pair.toml"

_COMMON = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
FAST = settings(max_examples=int(os.environ.get("MULTIARM_SCA_FUZZ_EXAMPLES", 300)), **_COMMON)
SLOW = settings(max_examples=10_000, **_COMMON)


# ------------------------------------------------------------------ a tiny TOML writer
def _key(k: str) -> str:
    return json.dumps(k, ensure_ascii=False)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, dt.date | dt.datetime | dt.time):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """``doc`` as TOML: scalars and inline tables at the top, then ``[geometry]``-like tables
    and ``[[robots]]``-like arrays of tables (anything else inline)."""
    lines, tables, arrays = [], [], []
    for k, v in doc.items():
        if isinstance(v, dict) and v and all(not isinstance(x, dict) for x in v.values()):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, table in tables:
        lines += ["", f"[{_key(k)}]", *(f"{_key(a)} = {_value(b)}" for a, b in table.items())]
    for k, items in arrays:
        for item in items:
            lines += ["", f"[[{_key(k)}]]", *(f"{_key(a)} = {_value(b)}" for a, b in item.items())]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ documents
NAMES = st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=12)
NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1.0, -1.0, 1e300, -1e300, 5e-324, 3.141592653589793, 180.0]),
    st.integers(-(2**63), 2**63 - 1),
)
SCALAR = st.one_of(
    NUMBER, NAMES, st.booleans(), st.datetimes(), st.dates(), st.times(),
)  # fmt: skip
ANY = st.recursive(
    SCALAR,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(NAMES, inner, max_size=3)),
    max_leaves=8,
)
VEC3 = st.lists(NUMBER, min_size=3, max_size=3)
JOINTS = st.lists(st.sampled_from([f"panda_joint{k}" for k in range(1, 8)]), min_size=1, max_size=7)

#: a valid value of each schema key
VALID = {
    "name": st.sampled_from(["left", "right", "middle", "panda-pair"]),
    "geometry": st.just({}),
    "mode": st.sampled_from(["mesh", "convex"]),
    "inflation": st.floats(0.0, 1.0),
    "intra_arm": st.booleans(),
    "urdf": st.sampled_from(["erd:panda_description/urdf/panda.urdf", "robot.urdf"]),
    "srdf": st.sampled_from(["erd:panda_description/srdf/panda.srdf", "robot.srdf"]),
    "xyz": st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
    "rpy": st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    "fixed": st.dictionaries(st.sampled_from(["panda_finger_joint1"]), st.floats(0, 0.04)),
    "xacro_args": st.dictionaries(NAMES, st.one_of(NAMES, st.booleans()), max_size=2),
    "robot": st.sampled_from(["left", "right"]),
    "joints": JOINTS,
    "task_frame": st.sampled_from(["panda_hand_tcp", "panda_link8"]),
    "feature_frames": st.lists(st.sampled_from(["panda_link3", "panda_link5"]), max_size=3),
    "base_frame": st.sampled_from(["panda_link0"]),
    "acceleration": st.one_of(
        st.floats(0.5, 20.0), st.lists(st.floats(0.5, 20.0), min_size=7, max_size=7)
    ),
    "jerk": st.floats(100.0, 1e4),
    "home": st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=7),
}


@st.composite
def _table(draw, kind: str, name: str | None = None) -> dict:
    """A valid table of ``kind``: the required keys and some of the optional ones."""
    optional = [k for k in SCHEMA[kind] if k not in ("name", "geometry", "robots", "arms")]
    chosen = draw(st.lists(st.sampled_from(optional), unique=True)) if optional else []
    table = {k: draw(VALID[k]) for k in chosen}
    if name is not None:
        table["name"] = name
    if kind == "robots":
        table.setdefault("urdf", draw(VALID["urdf"]))
    if kind == "arms":
        table["robot"] = name
        table.setdefault("joints", draw(JOINTS))
        table.setdefault("task_frame", draw(VALID["task_frame"]))
    return table


def _typo(key: str, draw) -> str:
    i = draw(st.integers(0, len(key)))
    how = draw(st.sampled_from(["drop", "swap", "insert"]))
    if how == "drop" and key:
        return key[: max(i - 1, 0)] + key[i:]
    if how == "swap" and len(key) > 1:
        i = min(i, len(key) - 2)
        return key[:i] + key[i + 1] + key[i] + key[i + 2 :]
    return key[:i] + draw(st.sampled_from("xyz_ae")) + key[i:]


@st.composite
def documents(draw) -> dict:
    """A scene document from the schema, then zero to four mutations."""
    names = ["left", "right", "middle"][: draw(st.integers(2, 3))]
    doc: dict = {"name": draw(VALID["name"])}
    if draw(st.booleans()):
        doc["geometry"] = draw(_table("geometry"))
    doc["robots"] = [draw(_table("robots", n)) for n in names]
    doc["arms"] = [draw(_table("arms", n)) for n in names]
    for _ in range(draw(st.integers(0, 4))):
        tables = [doc]  # the tables still there after the earlier mutations
        for v in doc.values():
            tables += (
                [v]
                if isinstance(v, dict)
                else [x for x in v if isinstance(x, dict)]
                if isinstance(v, list)
                else []
            )
        table = draw(st.sampled_from(tables))
        how = draw(st.sampled_from(["rename", "delete", "add", "value", "vec"]))
        keys = list(table)
        if how == "add" or not keys:
            table[draw(NAMES) or "k"] = draw(ANY)
            continue
        key = draw(st.sampled_from(keys))
        if how == "rename":
            table[_typo(key, draw) or "k"] = table.pop(key)
        elif how == "delete":
            del table[key]
        elif how == "vec":
            table[key] = draw(VEC3)
        else:
            table[key] = draw(ANY)
    return doc


def _read(tmp: Path, data: bytes) -> None:
    path = tmp / "scene.toml"
    path.write_bytes(data)
    try:
        read_scene_file(path)
    except SceneError as exc:
        assert str(exc) and "\n" not in str(exc).strip()  # one line


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _random_bytes(tmp, data: bytes) -> None:
    _read(tmp, data)


def _flipped(tmp, draw) -> None:
    text = bytearray(PANDA.read_bytes())
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(text) - 1))
        text[i] = draw(st.integers(0, 255))
    _read(tmp, bytes(text))


def _document(tmp, doc: dict) -> None:
    _read(tmp, to_toml(doc).encode("utf-8", "surrogatepass"))
    try:  # the same table as a recorded scene (no file)
        spec_from_dict(doc, None, "recorded")
    except SceneError:
        pass


@FAST
@given(data=st.binary(max_size=2000))
def test_random_bytes(tmp, data):
    _random_bytes(tmp, data)


@FAST
@given(data=st.data())
def test_a_shipped_scene_with_bytes_changed(tmp, data):
    _flipped(tmp, data.draw)


#: found by the 10 000-example run: a key holding a newline made a two-line message
NEWLINE_KEY = {
    "name": "left",
    "robots": [{"name": n, "urdf": "robot.urdf"} for n in ("left", "right")],
    "arms": [
        {"name": n, "robot": n, "joints": ["j1"], "task_frame": "t"} for n in ("left", "right")
    ],
    "\n": 0.0,
}
NEWLINE_KEY_FREE = {k: v for k, v in NEWLINE_KEY.items() if k != "\n"}


@FAST
@example(doc=NEWLINE_KEY)
@example(doc={**NEWLINE_KEY_FREE, "robots": [{"name": "a\nb", "urdf": "package://p\nq/x"}]})
@given(doc=documents())
def test_documents_from_the_schema_mutated(tmp, doc):
    _document(tmp, doc)


@pytest.mark.slow
@SLOW
@given(data=st.binary(max_size=2000))
def test_random_bytes_10k(tmp, data):
    _random_bytes(tmp, data)


@pytest.mark.slow
@SLOW
@given(data=st.data())
def test_a_shipped_scene_with_bytes_changed_10k(tmp, data):
    _flipped(tmp, data.draw)


@pytest.mark.slow
@SLOW
@given(doc=documents())
def test_documents_from_the_schema_mutated_10k(tmp, doc):
    _document(tmp, doc)


def test_the_generated_documents_are_toml_and_some_are_scenes(tmp):
    """The writer's output parses back to the document (so the fuzz reaches the schema)."""
    import tomllib

    doc = {
        "name": "x",
        "geometry": {"mode": "mesh", "inflation": 0.0},
        "robots": [{"name": "left", "urdf": "a.urdf", "xyz": [1.0, 0.0, 0.0]},
                   {"name": "right", "urdf": "a.urdf", "fixed": {"j": 0.5}}],
        "arms": [{"name": "left", "joints": ["j1"], "task_frame": "t"},
                 {"name": "right", "joints": ["j1"], "task_frame": "t"}],
    }  # fmt: skip
    assert tomllib.loads(to_toml(doc)) == doc
    path = tmp / "ok.toml"
    path.write_text(to_toml(doc))
    spec = read_scene_file(path)
    assert [r.xyz for r in spec.robots] == [(1.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
