"""DVC experiments and the Prefect flow on the reproduced end-to-end workspace (a copy)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from assemlm.stages import stage_order

from .conftest import DVC, mlflow_runs, run

pytestmark = pytest.mark.slow


def test_experiment_shows_changed_params_and_metrics(reproduced: Path):
    """A verification threshold changed as a DVC experiment: only ``verify`` reruns, and the
    experiment, its metrics and its MLflow run show the change."""
    run([*DVC, "exp", "run", "-S", "sim.penetration_share=0.5", "-n", "loose-penetration"], reproduced)
    shown = json.loads(run([*DVC, "exp", "show", "--json"], reproduced).stdout)
    names = {e.get("name") for commit in shown for e in commit.get("experiments") or []}
    assert "loose-penetration" in names, shown
    diff = json.loads(run([*DVC, "metrics", "diff", "--json"], reproduced).stdout)
    changed = diff["metrics/verify.json"]
    assert "identity.test.failures.penetration" in changed, changed
    assert "metrics/eval.json" not in diff, diff
    _, runs = mlflow_runs(reproduced)
    verify = [r for r in runs if r.data.tags["stage"] == "verify"]
    assert {r.data.params["sim.penetration_share"] for r in verify} == {"0.01", "0.5"}
    assert "loose-penetration" in {r.data.tags["dvc_experiment"] for r in verify}
    assert not [r for r in runs if r.data.tags["stage"] == "evaluate" and r.data.tags["dvc_experiment"] != "workspace"]
    run(["git", "checkout", "--", "params.yaml", "dvc.lock", "metrics"], reproduced)
    run([*DVC, "checkout"], reproduced)


def test_prefect_flow_runs_every_stage_through_dvc(reproduced: Path, prefect_harness):
    sys.path.insert(0, str(reproduced / "flows"))
    try:
        from pipeline import metrics_artifact_key, pipeline
    finally:
        sys.path.pop(0)
    from prefect.client.orchestration import get_client

    results = pipeline(overrides={"sim.penetration_share": 0.2}, workdir=str(reproduced), experiment_name="flow-exp")
    assert list(results) == stage_order()
    assert results["evaluate"]["oracle-quantized"]["test"]["All"]["sr"] == 1.0
    with get_client(sync_client=True) as client:
        keys = {a.key for a in client.read_artifacts()}
    assert {metrics_artifact_key(name) for name in stage_order()} <= keys
    client_ml, runs = mlflow_runs(reproduced)
    parents = [r for r in runs if r.data.tags["stage"] == "pipeline"]
    assert parents and parents[-1].data.params["sim.penetration_share"] == "0.2"
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    # only verify was out of date
    assert {r.data.tags["stage"] for r in children} == {"verify"}
    # the runs carry the experiment they were saved as, not "workspace"
    assert {r.data.tags["dvc_experiment"] for r in [parents[0], *children]} == {"flow-exp"}
    shown = run([*DVC, "exp", "show", "--json"], reproduced).stdout
    assert "flow-exp" in shown


def test_the_flow_runs_the_twin_alone(reproduced: Path, prefect_harness):
    sys.path.insert(0, str(reproduced / "flows"))
    try:
        from pipeline import pipeline
    finally:
        sys.path.pop(0)
    assert list(pipeline(workdir=str(reproduced), stages=["twin"])) == ["twin"]
    with pytest.raises(ValueError, match="no stage"):
        pipeline(workdir=str(reproduced), stages=["twins"])
