"""Conventions of every ``multiarm-sca`` command: the version, -v/-q and the ``multiarm_sca``
logger, ``--json -``, exit codes 2 (usage) and 1 (failed work), missing extras and command
modules that fail to import."""

from __future__ import annotations

import json
import logging
import sys

import pytest

import multiarm_sca
from multiarm_sca import cli
from multiarm_sca.cli import main
from multiarm_sca.commands import common, program


def test_version_is_defined_once(capsys):
    from importlib import metadata

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"multiarm-sca {multiarm_sca.__version__}"
    assert metadata.version("multiarm-sca") == multiarm_sca.__version__


def _levels(monkeypatch, argv) -> list[int]:
    """The multiarm_sca logger's effective level while ``scene list`` runs with ``argv``."""
    from multiarm_sca.commands import scene

    seen = []
    real = scene._list

    def spy(args):
        seen.append(logging.getLogger("multiarm_sca").getEffectiveLevel())
        return real(args)

    monkeypatch.setattr(scene, "_list", spy)
    assert main(argv) == 0
    return seen


@pytest.mark.parametrize(
    ("argv", "level"),
    [
        (["scene", "list"], logging.INFO),
        (["-q", "scene", "list"], logging.WARNING),
        (["scene", "list", "--quiet"], logging.WARNING),
        (["scene", "list", "-v"], logging.DEBUG),
        (["--verbose", "scene", "list"], logging.DEBUG),
    ],
)
def test_verbose_and_quiet_set_the_package_logger(monkeypatch, argv, level):
    before = logging.getLogger("multiarm_sca").level
    assert _levels(monkeypatch, argv) == [level]
    assert logging.getLogger("multiarm_sca").level == before  # restored afterwards


def test_every_command_takes_verbose_and_quiet():
    parser = cli.build_parser()
    leaves = list(cli._leaf_parsers(parser))
    assert len(leaves) > len(cli.COMMAND_MODULES)
    for leaf in leaves:
        opts = leaf._option_string_actions
        assert {"-v", "--verbose", "-q", "--quiet"} <= set(opts), leaf.prog


def test_log_records_go_to_stderr_and_respect_quiet(monkeypatch, capsys):
    from multiarm_sca.commands import scene

    def talk(args):
        logging.getLogger("multiarm_sca.test").info("progress note")
        print("result")
        return 0

    monkeypatch.setattr(scene, "_list", talk)
    assert main(["scene", "list"]) == 0
    out = capsys.readouterr()
    assert out.out == "result\n" and "progress note" in out.err
    assert main(["scene", "list", "-q"]) == 0
    assert "progress note" not in capsys.readouterr().err


def test_json_dash_writes_only_json_to_stdout(capsys):
    rc = main(["bench", "--model", "panda-pair-absent.npz", "--json", "-"])
    assert rc == 1  # the work failed: the model file does not exist
    capsys.readouterr()
    from multiarm_sca.runtime import shipped_model_path

    model = str(shipped_model_path("panda-pair"))
    rc = main(["bench", "--model", model, "--steps", "100", "--peer-repeats", "0", "--json", "-"])
    out = capsys.readouterr()
    assert rc == 0
    data = json.loads(out.out)  # nothing but the JSON document
    assert set(data) == {"results", "peers"}
    assert "model" in out.err  # the human-readable report went to stderr


def test_write_json_to_a_file(tmp_path):
    path = tmp_path / "sub" / "x.json"
    assert common.write_json(path, {"a": 1}) == str(path)
    assert json.loads(path.read_text()) == {"a": 1}


@pytest.mark.parametrize(
    ("argv", "code"),
    [
        (["scene", "show"], 2),  # argparse: missing argument
        (["dataset", "generate", "--sampler", "nope", "--n", "1", "--out", "x"], 2),
        (["train", "--dataset", "d.zarr", "--out", "m.npz", "--budget", "0"], 2),  # UsageError
        (["simulate", "--scenario", "swap", "--near-field"], 2),  # UsageError: no --model
        ([], 2),  # no command
        (["scene", "show", "no-such-scene"], 1),  # the work failed
        (["train", "--dataset", "absent.zarr", "--out", "m.npz"], 1),
    ],
)
def test_exit_codes_separate_usage_errors_from_failed_work(capsys, argv, code):
    assert main(argv) == code
    err = capsys.readouterr().err
    if argv and code == 1:
        assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")


def test_a_missing_extra_is_named_in_one_line(monkeypatch, capsys):
    monkeypatch.setattr(
        common, "missing_packages", lambda extra: ["scikit-learn"] if extra == "train" else []
    )
    assert main(["train", "--dataset", "d.zarr", "--out", "m.npz"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "error: 'multiarm-sca train' needs the [train] extra (missing: scikit-learn); "
        "install it with: pip install 'multiarm-sca[train]'"
    ]
    assert main(["scene", "list"]) == 0  # the runtime commands need no extra


def test_the_extras_table_matches_pyproject():
    tomllib = pytest.importorskip("tomllib")
    from pathlib import Path

    meta = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    extras = meta["project"]["optional-dependencies"]
    for command, needed in cli.COMMAND_EXTRAS.items():
        assert set(needed) <= set(extras), command
    assert set(cli.COMMAND_EXTRAS) == set(cli.COMMAND_MODULES)
    installed = common.extra_requirements()
    if installed:  # the installed metadata is this pyproject's (make reinstalls on change)
        assert set(installed) >= set(extras) - {"all"}


def test_a_command_module_that_fails_to_import_is_reported(monkeypatch, capsys):
    monkeypatch.setattr(program, "COMMAND_MODULES", (*cli.COMMAND_MODULES, "broken"))
    monkeypatch.setitem(sys.modules, "multiarm_sca.commands.broken", None)  # import fails
    assert main(["scene", "list"]) == 0
    err = capsys.readouterr().err
    assert "the 'broken' command failed to import" in err
    assert main(["broken", "--anything"]) == 1
    assert "failed to import" in capsys.readouterr().err


def test_train_input_names_match_the_learning_layer():
    from multiarm_sca.commands.train import INPUTS
    from multiarm_sca.learning.data import INPUTS as LEARNING_INPUTS

    assert INPUTS == LEARNING_INPUTS
    from multiarm_sca.commands.train import PROXIMITY_LENGTH
    from multiarm_sca.learning.workflow import AUTO_INPUTS
    from multiarm_sca.scene.distances import DEFAULT_PROXIMITY_LENGTH

    assert PROXIMITY_LENGTH == DEFAULT_PROXIMITY_LENGTH and set(AUTO_INPUTS) <= set(INPUTS)
