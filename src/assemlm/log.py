"""Logging for the ``assemlm`` commands: one verbosity, third-party noise silenced by default.

Verbosity (``-v``/``-q`` on the command line, or ``ASSEMLM_VERBOSITY``, which reaches the
processes DVC and Prefect start): 0 (default) -- our messages at INFO, other libraries' at
WARNING; 1 (``-v``) -- ours at DEBUG, theirs at INFO; 2 (``-vv``) -- everything at DEBUG;
-1 (``-q``) -- warnings and errors only, no progress bars; -2 (``-qq``) -- errors only.
Messages go to stderr; results a command is asked for (tables, JSON) go to stdout.
"""

from __future__ import annotations

import builtins
import contextlib
import importlib
import logging
import os
import sys
import warnings
from collections.abc import Iterator
from types import ModuleType

VERBOSITY_ENV = "ASSEMLM_VERBOSITY"
#: Libraries whose INFO messages (and warnings, for the chattiest) bury ours.
QUIET_AT_DEFAULT = {
    "alembic": logging.WARNING,
    "accelerate": logging.WARNING,
    "asyncio": logging.WARNING,
    "distributed": logging.WARNING,
    "filelock": logging.WARNING,
    "fsspec": logging.WARNING,
    "httpx": logging.WARNING,
    "matplotlib": logging.WARNING,
    "mlflow": logging.WARNING,
    "numba": logging.WARNING,
    "PIL": logging.WARNING,
    "prefect": logging.WARNING,
    "torch": logging.WARNING,
    "trimesh": logging.ERROR,  # warns per malformed face of real meshes; ingest reports repairs
    "urllib3": logging.WARNING,
}
#: The variables :func:`configure` sets at the default verbosity and below.
QUIET_ENVIRONMENT = (
    "PYTHONWARNINGS",
    "PREFECT_LOGGING_LEVEL",
    "MLFLOW_LOGGING_LEVEL",
    "TRANSFORMERS_VERBOSITY",
    "HF_HUB_DISABLE_PROGRESS_BARS",
)
#: ``-W`` filters: the resource tracker's "leaked semaphore" warning after a pool is killed;
#: numpy's 0/0 warnings inside trimesh's mass properties (the volume of an open real part or
#: of an empty intersection, which validation handles).
QUIET_WARNINGS = ("ignore:resource_tracker:UserWarning", "ignore::RuntimeWarning:trimesh.triangles")


def verbosity() -> int:
    """The verbosity in force: ``ASSEMLM_VERBOSITY`` (default 0), clipped to -2..2."""
    try:
        return max(-2, min(2, int(os.environ.get(VERBOSITY_ENV, "0"))))
    except ValueError:
        return 0


def show_progress() -> bool:
    """Progress bars are shown unless the verbosity is below the default."""
    return verbosity() >= 0


def tqdm_disable() -> bool | None:
    """tqdm's ``disable``: off below the default verbosity, else tqdm's own choice (None:
    shown on a terminal only)."""
    return None if show_progress() else True


class StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a message is emitted (a test's capture, a
    redirected stream), never to a stream closed since."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def _apply_warning_option(option: str) -> None:
    """One ``-W`` option (``action:message:category:module``) as a filter of this process."""
    action, message, category, module = (option.split(":") + [""] * 4)[:4]
    warnings.filterwarnings(action, message=message, category=getattr(builtins, category or "Warning"), module=module)


def configure(level: int | None = None) -> int:
    """Set up logging for verbosity ``level`` (default: :func:`verbosity`): one stderr handler
    on the root logger (replacing the one an earlier call added), the levels above; records
    the verbosity in ``ASSEMLM_VERBOSITY`` for child processes and returns it."""
    level = verbosity() if level is None else max(-2, min(2, level))
    os.environ[VERBOSITY_ENV] = str(level)
    ours = {-2: logging.ERROR, -1: logging.WARNING, 0: logging.INFO}.get(level, logging.DEBUG)
    handler = StderrHandler()
    handler.setFormatter(logging.Formatter("%(message)s" if level <= 0 else "%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers = [h for h in root.handlers if not isinstance(h, StderrHandler)] + [handler]
    root.setLevel(logging.DEBUG if level >= 2 else logging.INFO if level == 1 else logging.WARNING)
    logging.getLogger("assemlm").setLevel(ours)
    for name, quiet in QUIET_AT_DEFAULT.items():
        logging.getLogger(name).setLevel(logging.NOTSET if level >= 1 else max(quiet, ours))
    if level < 1:  # libraries that set their own levels when imported read these
        os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
        os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")
        os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
        os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")  # "Loading weights" bars
        for option in QUIET_WARNINGS:
            if option not in sys.warnoptions:
                sys.warnoptions.append(option)  # what multiprocessing passes to its helpers
        present = os.environ.get("PYTHONWARNINGS", "")
        if missing := [option for option in QUIET_WARNINGS if option not in present]:
            os.environ["PYTHONWARNINGS"] = ",".join(filter(None, [present, *missing]))
        for option in QUIET_WARNINGS:  # this process too (its filters were set at start)
            _apply_warning_option(option)
    return level


@contextlib.contextmanager
def output_silenced() -> Iterator[None]:
    """File descriptors 1 and 2 point to /dev/null meanwhile (C code printing, not just Python)."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = [os.dup(fd) for fd in (1, 2)]
    try:
        with open(os.devnull, "w") as devnull:
            for fd in (1, 2):
                os.dup2(devnull.fileno(), fd)
            yield
    finally:
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)


def quiet_import(name: str) -> ModuleType:
    """Import module ``name`` without what it prints at import (pybullet's build-time banner,
    on stderr), unless the verbosity is above the default."""
    if name in sys.modules or verbosity() >= 1:
        return importlib.import_module(name)
    with output_silenced():
        return importlib.import_module(name)


def print_error(message: object) -> None:
    """``error: <message>`` on stderr: red on a terminal, never folded (a path in it stays one
    piece to copy) and never read as rich markup (``[...]`` in a message is text)."""
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True).print(f"[red]error:[/red] {escape(str(message))}", highlight=False, soft_wrap=True)
