"""Progress bars: shown on stderr when the multiarm_sca logger is enabled for INFO, silenced by
-q/--quiet and MULTIARM_SCA_PROGRESS=0, never touching stdout or the JSON outputs."""

from __future__ import annotations

import json
import logging
import re

import pytest

from multiarm_sca.cli import main
from multiarm_sca.progress import ENV, progress, progress_enabled

SIM = ["simulate", "--no-sca", "--scenario", "swap", "--episodes", "2", "--duration", "0.1"]


@pytest.fixture(autouse=True)
def _progress_env(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)


def test_enabled_follows_the_logger_level_and_the_environment(monkeypatch):
    logger = logging.getLogger("multiarm_sca")
    old = logger.level
    try:
        logger.setLevel(logging.INFO)
        assert progress_enabled()
        monkeypatch.setenv(ENV, "0")
        assert not progress_enabled()
        monkeypatch.setenv(ENV, "1")
        logger.setLevel(logging.WARNING)
        assert not progress_enabled()
        logger.setLevel(logging.DEBUG)
        assert progress_enabled()
    finally:
        logger.setLevel(old)


def test_bar_names_the_step_on_stderr(capsys):
    logger = logging.getLogger("multiarm_sca")
    old = logger.level
    logger.setLevel(logging.INFO)
    try:
        with progress(3, "work", unit="item") as bar:
            for name in ("first", "second", "third"):
                bar.step(name)
                bar.advance()
    finally:
        logger.setLevel(old)
    cap = capsys.readouterr()
    assert cap.out == ""
    assert "work" in cap.err and "3/3" in cap.err and "third" in cap.err


def test_library_calls_show_no_bar_by_default(capsys):
    # outside the CLI the logger level is unset: the root's WARNING applies
    assert logging.getLogger("multiarm_sca").level == logging.NOTSET
    with progress(2, "quiet", unit="item") as bar:
        assert not bar.shown
        bar.step("x")
        bar.advance(2)
    assert capsys.readouterr().err == ""


def _without_timing(out: str) -> list[str]:
    """The simulate table without its step-time columns (wall-clock, differs per run), found
    by their headers."""
    rows = [re.split(r"\s{2,}", line.strip()) for line in out.splitlines()]
    if not rows:
        return []
    timing = {i for i, h in enumerate(rows[0]) if h.startswith("step p")}
    return ["  ".join(c for i, c in enumerate(cols) if i not in timing) for cols in rows]


def _json_without_timing(path) -> list[dict]:
    rows = json.loads(path.read_text())
    return [{k: v for k, v in r.items() if "latency" not in k and "_us" not in k} for r in rows]


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_simulate_bar_on_stderr_quiet_silences_it_stdout_and_json_unchanged(tmp_path, capsys, jobs):
    assert main([*SIM, "--jobs", jobs, "--json", str(tmp_path / "a.json")]) == 0
    shown = capsys.readouterr()
    assert "simulate" in shown.err and "2/2" in shown.err and "episode" in shown.err
    assert "swap seed" in shown.err  # the current step is named
    assert "\r" not in shown.out and "episode/s" not in shown.out

    assert main(["-q", *SIM, "--jobs", jobs, "--json", str(tmp_path / "b.json")]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == ""
    assert _without_timing(quiet.out) == _without_timing(shown.out)
    assert _json_without_timing(tmp_path / "a.json") == _json_without_timing(tmp_path / "b.json")


def test_environment_variable_hides_the_bar(monkeypatch, capsys):
    monkeypatch.setenv(ENV, "0")
    assert main([*SIM, "--episodes", "1", "--jobs", "1"]) == 0
    assert capsys.readouterr().err == ""


def test_quiet_level_is_restored_after_a_command(capsys):
    logger = logging.getLogger("multiarm_sca")
    assert main(["-q", *SIM, "--episodes", "1", "--jobs", "1"]) == 0
    assert logger.level == logging.NOTSET
    capsys.readouterr()


def test_lines_mode_writes_one_header_per_step_and_quiet_silences_it(capsys):
    logger = logging.getLogger("multiarm_sca")
    old = logger.level
    try:
        logger.setLevel(logging.INFO)
        with progress(3, "chain", unit="step", lines=True) as bar:
            assert bar.shown
            for name in ("first", "second", "third"):
                bar.step(name)
                bar.advance()
        err = capsys.readouterr().err
        lines = err.splitlines()
        assert [x.split(" (")[0] for x in lines] == [
            "chain step 1/3: first",
            "chain step 2/3: second",
            "chain step 3/3: third",
        ]
        assert all(x.endswith(" s so far)") for x in lines) and "\r" not in err
        logger.setLevel(logging.WARNING)
        with progress(3, "chain", lines=True) as bar:
            assert not bar.shown
            bar.step("first")
        assert capsys.readouterr().err == ""
    finally:
        logger.setLevel(old)


def test_verbosity_follows_quiet_default_and_verbose(monkeypatch):
    from multiarm_sca.progress import detail_enabled, verbosity

    logger = logging.getLogger("multiarm_sca")
    old = logger.level
    try:
        for level, want in ((logging.WARNING, 0), (logging.INFO, 1), (logging.DEBUG, 2)):
            logger.setLevel(level)
            assert verbosity() == want and detail_enabled() == (want == 2)
        logger.setLevel(logging.INFO)
        monkeypatch.setenv(ENV, "0")  # no bars; -v detail stays
        assert verbosity() == 0
    finally:
        logger.setLevel(old)
