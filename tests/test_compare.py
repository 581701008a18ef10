"""``assemlm compare``: only the params and metrics that differ, on real MLflow runs."""

from __future__ import annotations

import json

import mlflow
import pytest

from assemlm.cli import main
from assemlm.compare import RunRow, differing


def test_differing_keys():
    rows = [
        RunRow(
            "a", "evaluate", "evaluate", "workspace", 1, {"seed": "0", "bench.points": "256"}, {"sr": 0.5, "n": 10.0}
        ),
        RunRow("b", "evaluate", "evaluate", "exp-1", 2, {"seed": "0", "bench.points": "128"}, {"sr": 0.7, "n": 10.0}),
        RunRow(
            "c",
            "evaluate",
            "evaluate",
            "exp-2",
            3,
            {"seed": "0", "bench.points": "128", "extra": "1"},
            {"sr": 0.5, "n": 10.0},
        ),
    ]
    assert differing(rows) == (["bench.points", "extra"], ["sr"])
    assert differing(rows, metrics_pattern="^n$") == (["bench.points", "extra"], [])


@pytest.fixture
def tracked(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("MLFLOW_ALLOW_FILE_STORE", "true")
    mlflow.set_tracking_uri(uri)
    experiment = mlflow.create_experiment("assemlm", artifact_location=(tmp_path / "artifacts").as_uri())
    for points, sr in ((256, 0.25), (128, 0.75)):
        with mlflow.start_run(experiment_id=experiment, run_name="evaluate", tags={"stage": "evaluate"}):
            mlflow.log_params({"seed": 0, "bench.points": points})
            mlflow.log_metrics({"identity.test.All.sr": sr, "identity.test.All.n": 67})
    with mlflow.start_run(experiment_id=experiment, run_name="ingest", tags={"stage": "ingest"}):
        mlflow.log_params({"seed": 1})
    return tmp_path


def test_compare_json_and_table(tracked, capsys):
    assert main(["compare", "--stage", "evaluate", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["params"] == ["bench.points"] and result["metrics"] == ["identity.test.All.sr"]
    assert [r["params"]["bench.points"] for r in result["runs"]] == ["256", "128"]  # oldest first
    assert [r["metrics"]["identity.test.All.sr"] for r in result["runs"]] == [0.25, 0.75]
    assert main(["compare", "--stage", "evaluate"]) == 0
    out = capsys.readouterr().out
    assert "bench.points" in out and "identity.test.All.sr" in out and "identity.test.All.n" not in out


def test_compare_needs_two_runs(tracked, capsys):
    assert main(["compare", "--stage", "ingest"]) == 1
    assert "nothing to compare" in capsys.readouterr().err
