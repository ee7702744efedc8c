"""The named safety configurations (runtime.safety): each preset's rows, the refusals, one
name on the CLI and one line in the README per preset."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from multiarm_sca.cli import main
from multiarm_sca.runtime import ControllerError, shipped_models
from multiarm_sca.runtime.safety import (
    DEFAULT_SAFETY,
    PRESETS,
    SAFETY_NAMES,
    safety_controller,
    safety_preset,
)
from multiarm_sca.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scene():
    return load_scene("panda-pair")


@pytest.fixture(scope="module")
def models(scene):
    return shipped_models(scene)


def test_each_preset_builds_its_rows(scene, models):
    nf = safety_controller(scene, "near-field")
    assert nf.near_field is not None and nf.models == []
    cl = safety_controller(scene, "classifier", models)
    assert cl.near_field is None and len(cl.models) == len(models) > 0
    mix = safety_controller(scene, "mix", models, near_field_options={"activation": 0.05})
    assert mix.near_field is not None and mix.near_field.activation == 0.05
    assert len(mix.models) == len(models)
    assert safety_controller(scene).near_field is not None  # the default
    assert DEFAULT_SAFETY == "near-field"
    assert safety_controller(scene, margin=0.02).settings.margin == 0.02


def test_contradictions_are_refused(scene, models):
    with pytest.raises(ControllerError, match=r"unknown safety preset 'bogus' \(known: "):
        safety_preset("bogus")
    with pytest.raises(ControllerError, match="needs the Γ models"):
        safety_controller(scene, "classifier")
    with pytest.raises(ControllerError, match="has no Γ rows"):
        safety_controller(scene, "near-field", models)


def test_one_name_on_the_cli_and_one_line_in_the_readme_per_preset(capsys):
    assert SAFETY_NAMES == tuple(PRESETS)
    assert main(["simulate", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    helptext = text[text.index("--safety NAME") :]
    for name in SAFETY_NAMES:
        assert f"{name} (" in helptext
    readme = (ROOT / "README.md").read_text()
    rows = re.findall(r"^\| `([a-z-]+)` \|", readme, flags=re.M)
    assert sorted(r for r in rows if r in PRESETS) == sorted(PRESETS)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--safety", "bogus"], "unknown safety preset"),
        (["--safety", "classifier"], "needs --model"),
        (["--safety", "near-field", "--model", "panda-pair"], "takes no --model"),
        (["--safety", "mix", "--model", "panda-pair", "--near-field"], "--near-field with"),
    ],
)
def test_cli_contradictions_are_usage_errors(argv, message, capsys):
    assert main(["simulate", *argv, "--episodes", "1"]) == 2
    assert message in capsys.readouterr().err


def test_cli_runs_a_preset(capsys):
    argv = ["simulate", "--safety", "mix", "--model", "panda-pair", "--scenario", "swap"]
    assert main([*argv, "--episodes", "1", "--duration", "0.2", "-q"]) == 0
    out = capsys.readouterr().out
    assert "swap" in out
