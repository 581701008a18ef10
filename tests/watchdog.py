"""A watchdog for the hangs that pytest-timeout cannot end (``pytest_plugins`` of tests/conftest.py).

pytest-timeout ends a test by SIGALRM's handler, which needs the main thread back in the
interpreter. A call into C that never returns while it holds the GIL (a pybullet or torch
call that spins or deadlocks) keeps that handler, and the plugin's timer thread too, from
ever running, and the suite waits until CI kills it, saying nothing of where. Here each
test arms faulthandler's watchdog, a C thread that needs no GIL: past ``timeout +
WATCHDOG_GRACE_S`` seconds it writes every thread's traceback to the real stderr and ends
the process, so that the hang becomes a crashed worker that names its test.
"""

from __future__ import annotations

import faulthandler
import os

import pytest

#: Seconds beyond pytest-timeout's ``timeout`` that the watchdog waits: the plugin stops
#: what it can first.
WATCHDOG_GRACE_S = 60.0
#: Seconds to use instead (the watchdog's own test sets it).
WATCHDOG_ENV = "ASSEMLM_TEST_WATCHDOG_S"

_stderr = None


def watchdog_seconds(config: pytest.Config) -> float:
    """The watchdog's delay (s); 0 (off) where the suite runs without a timeout."""
    if override := os.environ.get(WATCHDOG_ENV):
        return float(override)
    try:
        timeout = float(config.getoption("timeout", None) or config.getini("timeout") or 0)
    except ValueError:  # pytest-timeout is not installed
        return 0.0
    return timeout + WATCHDOG_GRACE_S if timeout > 0 else 0.0


def pytest_configure(config: pytest.Config) -> None:
    """Keep a copy of the stderr that output capture will replace during tests."""
    global _stderr
    _stderr = os.fdopen(os.dup(2), "w")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item):
    seconds = watchdog_seconds(item.config)
    if seconds <= 0:
        return (yield)
    faulthandler.dump_traceback_later(seconds, exit=True, file=_stderr)
    try:
        return (yield)
    finally:
        faulthandler.cancel_dump_traceback_later()
