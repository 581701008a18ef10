"""MLflow tracking: every run lands in its own workspace's store, or in the user's."""

from __future__ import annotations

import os
from pathlib import Path

import mlflow
import pytest

from assemlm import tracking
from assemlm.config import PROJECT_ROOT, load_params


@pytest.fixture
def params():
    return load_params(PROJECT_ROOT / "params.yaml")


def stages_in(store: str) -> list[str]:
    client = mlflow.tracking.MlflowClient(store)
    experiment = client.get_experiment_by_name("assemlm")
    if experiment is None:
        return []
    return sorted(r.data.tags["stage"] for r in client.search_runs([experiment.experiment_id]))


def store(root: Path) -> str:
    return f"sqlite:///{root / '.mlflow' / 'mlflow.db'}"


def test_two_workspaces_in_one_process_log_to_their_own_stores(params, tmp_path: Path, monkeypatch):
    """MLflow exports the URI it is given to os.environ, where a user's URI is read: the
    second workspace must not inherit the first's."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    first, second = tmp_path / "first", tmp_path / "second"
    with tracking.tracked_run("ingest", params, first):
        pass
    assert "MLFLOW_TRACKING_URI" not in os.environ
    with tracking.tracked_run("generate", params, second):
        pass
    assert stages_in(store(first)) == ["ingest"] and stages_in(store(second)) == ["generate"]


def test_the_users_tracking_uri_wins_and_is_kept(params, tmp_path: Path, monkeypatch):
    shared = f"sqlite:///{tmp_path / 'shared.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", shared)
    for stage, root in (("ingest", tmp_path / "first"), ("generate", tmp_path / "second")):
        with tracking.tracked_run(stage, params, root):
            pass
    assert os.environ["MLFLOW_TRACKING_URI"] == shared
    assert stages_in(shared) == ["generate", "ingest"]
