"""The suite's watchdog (``tests/watchdog.py``) ends a test that pytest-timeout cannot stop."""

from __future__ import annotations

import subprocess
import sys
import time

from assemlm.config import PROJECT_ROOT

from .watchdog import WATCHDOG_ENV

#: A test that pytest-timeout cannot end: SIGALRM blocked, as a call into C that holds the
#: GIL keeps its handler from running.
HANG = """
import signal
import time


def test_that_hangs_out_of_reach_of_sigalrm():
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
    time.sleep(120)
"""


def test_a_test_that_the_timeout_cannot_stop_ends_its_run_naming_itself(tmp_path):
    (tmp_path / "test_hang.py").write_text(HANG)
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "tests.watchdog", "--timeout", "1", str(tmp_path)],
        cwd=PROJECT_ROOT,
        env={"PATH": "/usr/bin:/bin", WATCHDOG_ENV: "3", "PYTHONPATH": str(PROJECT_ROOT)},
        capture_output=True,
        text=True,
        timeout=100,
    )
    assert proc.returncode != 0
    assert time.monotonic() - start < 60
    assert "Timeout" in proc.stderr and "test_that_hangs_out_of_reach_of_sigalrm" in proc.stderr, proc.stderr
