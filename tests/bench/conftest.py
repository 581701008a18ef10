"""One small asset store and one bench, generated once per session and shared by the bench
tests (read-only: tests that change things copy or generate into their own folders).

``generate`` fans out through Prefect task runners; the shared ``prefect_harness`` server
keeps it from starting a temporary server per call.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from assemlm.assets.ingest import ingest
from assemlm.bench.generate import generate

from .small import small_params


@pytest.fixture(scope="session")
def assets(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("assets")
    ingest(small_params(), out, progress=False)
    return out


@pytest.fixture(scope="session")
def bench(assets: Path, prefect_harness, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "bench"
    generate(small_params(), assets, out, progress=False)
    return out
