"""Bench tests share one Prefect test server: ``generate`` fans out through Prefect task
runners, which would otherwise start a temporary server per call."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _prefect_api(prefect_harness):
    yield
