"""``read_manifest``: every bad manifest is an error naming the file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from assemlm.bench.shards import MANIFEST_FILE, read_manifest


@pytest.mark.parametrize(
    ("content", "error", "message"),
    [
        (None, FileNotFoundError, "no AssemBench manifest"),
        (b'{"shards": [\x01]}', ValueError, "not a valid manifest \\(not JSON"),
        (b"\xff\xfe\x00garbage", ValueError, "not a valid manifest \\(not JSON"),
        (b"[1, 2]", ValueError, "not a valid manifest \\(a JSON list, not an object\\)"),
    ],
)
def test_bad_manifests_name_the_file(tmp_path: Path, content: bytes | None, error: type, message: str):
    if content is not None:
        (tmp_path / MANIFEST_FILE).write_bytes(content)
    with pytest.raises(error, match=f"{re.escape(str(tmp_path / MANIFEST_FILE))}: {message}"):
        read_manifest(tmp_path)


def test_a_good_manifest_reads(tmp_path: Path):
    (tmp_path / MANIFEST_FILE).write_text('{"content_hash": "ab", "shards": []}')
    assert read_manifest(tmp_path) == {"content_hash": "ab", "shards": []}
