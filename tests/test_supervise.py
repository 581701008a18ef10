"""The supervisor (assemlm.supervise): nothing a supervised body starts outlives it, however
the body or the supervisor ends (DESIGN: no stage leaves a process behind)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

from assemlm.supervise import can_supervise, descendants

pytestmark = pytest.mark.skipif(not can_supervise(), reason="supervision needs Linux /proc and prctl")

#: A body that starts every kind of process a stage does: a forked pool worker, a spawned
#: one, a server in a session of its own, and an orphan (its parent exits at once); it
#: writes "ready" when all run, then sleeps (or exits with status 3 when told to).
BODY = textwrap.dedent(
    """
    import multiprocessing, os, subprocess, sys, time
    from assemlm.supervise import supervised

    def sleeper():
        time.sleep(600)

    def body():
        pool_fork = multiprocessing.get_context("fork").Process(target=sleeper, daemon=True)
        pool_spawn = multiprocessing.get_context("spawn").Process(target=sleeper, daemon=True)
        pool_fork.start(); pool_spawn.start()
        subprocess.Popen(["sleep", "600"], start_new_session=True)
        subprocess.run(["sh", "-c", "sleep 600 & exit 0"])  # the orphan
        open(sys.argv[1], "w").write("ready")
        if sys.argv[2] == "exit":
            return 3
        time.sleep(600)
        return 0

    if __name__ == "__main__":
        sys.exit(supervised(body))
    """
)


def marked(token: str) -> list[int]:
    """The pids of living processes whose environment holds ``token``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if token.encode() in (entry / "environ").read_bytes():
                    stat = (entry / "stat").read_text()
                    if stat.rpartition(")")[2].split()[0] != "Z":
                        found.append(int(entry.name))
            except OSError:
                continue
    return found


def wait_until(predicate, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


def start(tmp_path: Path, mode: str = "sleep") -> tuple[subprocess.Popen, str, Path]:
    token = uuid.uuid4().hex
    ready = tmp_path / "ready"
    env = {**os.environ, "SUPERVISE_TEST": token}
    env.pop("ASSEMLM_SUPERVISED", None)
    script = tmp_path / "body.py"
    script.write_text(BODY)
    proc = subprocess.Popen([sys.executable, str(script), str(ready), mode], env=env)
    assert wait_until(ready.exists, 60), "the body never got ready"
    if mode == "sleep":  # the supervisor, the body, its two pool processes, the server, the orphan
        assert wait_until(lambda: len(marked(token)) >= 6, 30), marked(token)
    return proc, token, ready


@pytest.fixture
def tokens():
    """Tokens of the bodies a test starts: whatever still runs at the end is killed."""
    started: list[str] = []
    yield started
    for token in started:
        for pid in marked(token):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def stage_of(proc: subprocess.Popen) -> int:
    """The supervised body's pid: the supervisor's child that leads its own process group."""
    return next(pid for pid in descendants(proc.pid) if os.getpgid(pid) == pid)


@pytest.mark.parametrize(
    "how",
    ["kill -9 supervisor", "kill -9 stage", "SIGTERM supervisor", "SIGINT supervisor", "SIGHUP supervisor"],
)
def test_nothing_outlives_a_killed_stage(tmp_path: Path, how: str, tokens):
    proc, token, _ = start(tmp_path)
    tokens.append(token)
    sig = {"kill": signal.SIGKILL, "SIGTERM": signal.SIGTERM, "SIGINT": signal.SIGINT, "SIGHUP": signal.SIGHUP}
    target = stage_of(proc) if how.endswith("stage") else proc.pid
    os.kill(target, sig[how.split()[0]])
    code = proc.wait(timeout=30)
    assert wait_until(lambda: not marked(token), 15), f"left running: {marked(token)}"
    if how.startswith("SIG"):
        assert code == 128 + sig[how.split()[0]]
    elif how == "kill -9 stage":
        assert code == 128 + signal.SIGKILL


def test_a_finished_body_gives_its_status_and_leaves_nothing(tmp_path: Path, tokens):
    proc, token, _ = start(tmp_path, mode="exit")
    tokens.append(token)
    assert proc.wait(timeout=30) == 3
    assert wait_until(lambda: not marked(token), 15), f"left running: {marked(token)}"


def test_nested_and_unsupported_runs_are_unsupervised(monkeypatch):
    from assemlm.supervise import supervised

    monkeypatch.setenv("ASSEMLM_SUPERVISED", "1")
    assert supervised(lambda: os.getpid()) == os.getpid()  # ran here, no fork
    monkeypatch.delenv("ASSEMLM_SUPERVISED")
    monkeypatch.setenv("LOCAL_RANK", "0")
    assert supervised(lambda: os.getpid()) == os.getpid()
