"""Every process a stage starts ends with it: the stage runs under a supervisor.

``assemlm <stage>`` forks: the parent (the process a shell, DVC or Prefect started) is the
supervisor, the child runs the stage in a process group of its own, so that its pools,
worker processes and temporary servers are one group to signal. Linux only (elsewhere the
stage runs unsupervised):

- the supervisor is a child subreaper (``prctl``): a grandchild orphaned by a dying worker
  is re-parented to it, not to init, so it is still found;
- SIGINT, SIGTERM or SIGHUP to the supervisor is passed on to the stage's group; what is
  left after ``GRACE_S`` seconds (or at a second signal) is killed;
- when the stage ends, however it ends (``kill -9`` of its process included), the
  supervisor kills what is left of its group and of its descendants, then exits with the
  stage's status (128 + the signal after a signal);
- when the supervisor dies (``kill -9`` of the supervisor, the parent's death), the stage
  gets SIGTERM from the kernel (``PR_SET_PDEATHSIG``) and kills its descendants and its
  group with itself.

Nested CLIs (the ranks of ``accelerate launch``, which owns its processes) run unsupervised:
``SUPERVISED_ENV`` or ``LOCAL_RANK`` in the environment.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path

SUPERVISED_ENV = "ASSEMLM_SUPERVISED"
GRACE_S = 10
PR_SET_PDEATHSIG = 1
PR_SET_CHILD_SUBREAPER = 36
FORWARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _prctl(option: int, value: int) -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:
        return False
    return libc.prctl(option, value, 0, 0, 0) == 0


def can_supervise() -> bool:
    """Linux (prctl, /proc), and not already under a supervisor or a distributed launcher."""
    return (
        sys.platform.startswith("linux")
        and Path("/proc/self/stat").exists()
        and SUPERVISED_ENV not in os.environ
        and "LOCAL_RANK" not in os.environ
    )


def parent_pids() -> dict[int, int]:
    """``{pid: parent pid}`` of every process visible in ``/proc``."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # gone meanwhile
            continue
        # pid (comm) state ppid ...: comm may hold spaces and parentheses.
        parents[int(entry.name)] = int(stat.rpartition(")")[2].split()[1])
    return parents


def descendants(pid: int) -> list[int]:
    """The pids of every living descendant of ``pid`` (children first)."""
    children: dict[int, list[int]] = {}
    for child, parent in parent_pids().items():
        children.setdefault(parent, []).append(child)
    found, frontier = [], [pid]
    while frontier:
        kids = children.get(frontier.pop(), [])
        found += kids
        frontier += kids
    return found


def kill_all(pids: list[int], sig: int = signal.SIGKILL) -> None:
    for pid in pids:
        try:
            os.kill(pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


def kill_group(pgid: int, sig: int = signal.SIGKILL) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _stage_dies_with_its_tree(signum, frame) -> None:
    """The stage's SIGTERM handler: its descendants and its group, itself included, killed.
    A forked pool worker inherits the handler: there it only ends that worker."""
    if os.getpid() != os.getpgid(0):
        os._exit(128 + signum)
    kill_all(descendants(os.getpid()))
    kill_group(0)


def _run_stage(body: Callable[[], int], supervisor: int) -> None:
    """The forked child: a group of its own, SIGTERM when the supervisor dies; never returns."""
    os.setpgid(0, 0)
    os.environ[SUPERVISED_ENV] = str(supervisor)
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != supervisor:  # the supervisor died before the prctl took effect
        os._exit(128 + signal.SIGTERM)
    signal.signal(signal.SIGTERM, _stage_dies_with_its_tree)
    sys.exit(body())


def _reap_orphans() -> None:
    """Wait for every child left (the orphans a subreaper inherits), without blocking."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def _end_everything(stage: int) -> None:
    """Kill what is left of the stage's group and of the supervisor's descendants; reap them."""
    for _ in range(3):  # a process may fork while the first pass kills
        kill_group(stage)
        kill_all(descendants(os.getpid()))
    _reap_orphans()


def supervised(body: Callable[[], int]) -> int:
    """Run ``body`` (returns an exit status) as a supervised stage; returns its exit status.

    Without supervision (see :func:`can_supervise`) ``body`` runs in this process."""
    if not can_supervise():
        return body()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    supervisor = os.getpid()
    _prctl(PR_SET_CHILD_SUBREAPER, 1)
    stage = os.fork()
    if stage == 0:
        _run_stage(body, supervisor)
    received: list[int] = []

    def forward(signum, frame) -> None:
        received.append(signum)
        if len(received) > 1:
            kill_group(stage)
            return
        kill_group(stage, signum)
        signal.alarm(GRACE_S)

    def grace_over(signum, frame) -> None:
        kill_group(stage)

    for sig in FORWARDED:
        signal.signal(sig, forward)
    signal.signal(signal.SIGALRM, grace_over)
    try:
        os.setpgid(stage, stage)  # also here: no signal may find the child still in our group
    except (PermissionError, ProcessLookupError):
        pass
    _, status = os.waitpid(stage, 0)
    signal.alarm(0)
    _end_everything(stage)
    if received:
        return 128 + received[0]
    code = os.waitstatus_to_exitcode(status)
    return code if code >= 0 else 128 - code
