"""Small file helpers shared by every stage: atomic writes, content hashes and JSON objects
read with errors that name the file."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any


def temporary_sibling(path: Path) -> Path:
    """A hidden temporary name beside ``path`` (same filesystem, so a rename is atomic)."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    tmp.write_text(text)
    tmp.replace(path)


def write_json_atomic(path: Path, data: Any) -> None:
    """Write ``data`` as indented, key-sorted JSON (a trailing newline) atomically."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_json_object(path: Path, what: str, missing: str) -> dict[str, Any]:
    """The JSON object stored in ``path``. Errors name the file: ``FileNotFoundError`` when it
    is absent (``missing`` says why or what to run), ``ValueError`` when it is not UTF-8 JSON
    or not an object (``what`` names what the file should have been)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {missing}")
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a valid {what} (not JSON: {exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: not a valid {what} (a JSON {type(value).__name__}, not an object)")
    return value
