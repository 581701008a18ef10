"""Verbosity (assemlm.log): one switch for our messages, third-party noise silenced by default."""

from __future__ import annotations

import logging
import subprocess
import sys

import pytest

from assemlm import log


@pytest.fixture
def restored_logging(monkeypatch):
    """Whatever configure() changes is put back after the test."""
    monkeypatch.setenv(log.VERBOSITY_ENV, "0")
    monkeypatch.setenv("PYTHONWARNINGS", "")
    names = ["", "assemlm", *log.QUIET_AT_DEFAULT]
    levels = {n: logging.getLogger(n).level for n in names}
    handlers = list(logging.getLogger().handlers)
    yield
    for n, level in levels.items():
        logging.getLogger(n).setLevel(level)
    logging.getLogger().handlers = handlers


@pytest.mark.parametrize(
    "level, ours, trimesh, progress",
    [
        (-2, logging.ERROR, logging.ERROR, False),
        (-1, logging.WARNING, logging.ERROR, False),
        (0, logging.INFO, logging.ERROR, True),
        (1, logging.DEBUG, logging.NOTSET, True),
    ],
)
def test_levels(restored_logging, level, ours, trimesh, progress):
    assert log.configure(level) == level
    assert logging.getLogger("assemlm").level == ours
    assert logging.getLogger("trimesh").level == trimesh
    assert log.show_progress() is progress and log.verbosity() == level
    assert sum(isinstance(h, log.StderrHandler) for h in logging.getLogger().handlers) == 1


def test_messages_go_to_stderr_and_quiet_drops_info(restored_logging, capsys):
    log.configure(0)
    logging.getLogger("assemlm.x").info("hello")
    logging.getLogger("mlflow.x").info("noise")
    captured = capsys.readouterr()
    assert captured.out == "" and "hello" in captured.err and "noise" not in captured.err
    log.configure(-1)
    logging.getLogger("assemlm.x").info("hello again")
    logging.getLogger("assemlm.x").warning("careful")
    err = capsys.readouterr().err
    assert "hello again" not in err and "careful" in err


def test_an_unreadable_verbosity_is_the_default(monkeypatch):
    monkeypatch.setenv(log.VERBOSITY_ENV, "loud")
    assert log.verbosity() == 0
    monkeypatch.setenv(log.VERBOSITY_ENV, "9")
    assert log.verbosity() == 2


@pytest.mark.parametrize("verbosity, banner", [("0", False), ("1", True)])
def test_the_pybullet_banner_is_shown_only_when_verbose(verbosity, banner):
    out = subprocess.run(
        [sys.executable, "-c", "from assemlm.bullet import pb; print('ok', pb.isConnected(0))"],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, log.VERBOSITY_ENV: verbosity},
        check=True,
    )
    assert out.stdout == "ok 0\n" and ("pybullet build time" in out.stderr) is banner


def test_trimesh_zero_volume_warnings_are_silenced_by_default(restored_logging):
    import warnings

    import trimesh

    def runtime_warnings(quiet: bool) -> list:
        flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if quiet:
                log.configure(0)
            flat.center_mass  # noqa: B018 (0/0: no volume)
        return [w for w in caught if issubclass(w.category, RuntimeWarning)]

    assert runtime_warnings(quiet=False)  # the warning exists: without configure() it shows
    assert runtime_warnings(quiet=True) == []
