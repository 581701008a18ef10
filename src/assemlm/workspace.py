"""Where the workspace is (the folder holding params.yaml and dvc.yaml) and its git state."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT_ENV = "ASSEMLM_ROOT"


def workspace_root(start: Path | None = None) -> Path:
    """The project workspace: ``$ASSEMLM_ROOT``, else ``$DVC_ROOT`` (set by DVC for stage
    commands; for ``dvc exp run --temp`` it names the parent repo), else the nearest folder
    at or above ``start`` (default: cwd) that holds ``params.yaml``."""
    for var in (ROOT_ENV, "DVC_ROOT"):
        if os.environ.get(var):
            return Path(os.environ[var]).resolve()
    here = (start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "params.yaml").is_file():
            return folder
    raise FileNotFoundError(f"no params.yaml at or above {here}; run from the project folder")


def git_revision(root: Path) -> str:
    """``HEAD``'s commit (with ``-dirty`` when tracked files changed), or ``unknown``."""

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True).stdout.strip()

    try:
        rev = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (subprocess.CalledProcessError, FileNotFoundError):
        return "unknown"
    return f"{rev}-dirty" if dirty else rev
