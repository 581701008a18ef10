"""The pipeline spine for real: DVC repro, experiments, MLflow runs and the Prefect flow.

Runs the registered stages on a small copy of the project (see ``conftest.FAST_SETTINGS``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from assemlm.config import load_params
from assemlm.stages import STAGE_BY_NAME, stage_order

from .conftest import run

pytestmark = pytest.mark.slow
DVC = [sys.executable, "-m", "dvc"]


def mlflow_runs(workspace: Path):
    import mlflow

    client = mlflow.tracking.MlflowClient(f"sqlite:///{workspace / '.mlflow' / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("assemlm")
    return client, client.search_runs([experiment.experiment_id], max_results=1000)


@pytest.fixture(scope="module")
def reproduced(workspace: Path) -> Path:
    run([*DVC, "repro"], workspace)
    run(["git", "add", "-A"], workspace)
    run(["git", "commit", "-q", "-m", "reproduced"], workspace)
    return workspace


def test_repro_writes_every_stage_and_the_table(reproduced: Path):
    for name in stage_order():
        stage = STAGE_BY_NAME[name]
        assert (reproduced / stage.metrics).is_file(), name
        for out in stage.outs:
            assert (reproduced / out).exists(), out
    metrics = json.loads((reproduced / "metrics/eval.json").read_text())
    oracle, identity = metrics["oracle-quantized"]["test"]["All"], metrics["identity"]["test"]["All"]
    assert oracle["sr"] == 1.0 and oracle["rmse_t"] <= 0.005
    assert identity["sr"] < 0.5 and identity["scd"] > 10 * oracle["scd"]
    assert "| **All** |" in (reproduced / "reports/eval/tables.md").read_text()


def test_release_cards_describe_the_evaluated_weights(reproduced: Path):
    from assemlm.fileio import file_sha256
    from assemlm.training.registry import WEIGHTS_TAG

    tables = json.loads((reproduced / "reports/eval/tables.json").read_text())
    manifest = json.loads((reproduced / "data/bench/manifest.json").read_text())
    for method, source in (("geometry-only", "models/warmup/model"), ("assemlm", "models/sft/model")):
        folder = reproduced / "models/release" / method
        record = json.loads((folder / "release.json").read_text())
        assert (
            record["weights_sha256"]
            == file_sha256(reproduced / source / "model.safetensors")
            == file_sha256(folder / "model.safetensors")
        )
        assert record["profile"] == "tiny" and record["data_content_hash"] == manifest["content_hash"]
        assert record["evaluation"]["test"][method] == tables["test"][method]["All"]
        card = (folder / "README.md").read_text()
        assert manifest["content_hash"] in card and "| identity |" in card and "## Intended use and limits" in card
        assert f"{100 * tables['test'][method]['All']['sr']:.1f}%" in card
    client, _ = mlflow_runs(reproduced)
    versions = [
        v
        for v in client.search_model_versions("name = 'assemlm'")
        if v.tags.get(WEIGHTS_TAG) == file_sha256(reproduced / "models/sft/model/model.safetensors")
    ]
    assert (
        versions
        and max(versions, key=lambda v: int(v.version)).description
        == (reproduced / "models/release/assemlm/README.md").read_text()
    )


def test_second_repro_is_a_no_op(reproduced: Path):
    out = run([*DVC, "repro"], reproduced).stdout
    assert "up to date" in out.lower(), out
    assert "Running stage" not in out


def test_stage_runs_are_in_mlflow_with_tags(reproduced: Path):
    _, runs = mlflow_runs(reproduced)
    stages = {r.data.tags["stage"] for r in runs}
    assert set(stage_order()) <= stages
    for r in runs:
        assert r.data.tags["params_hash"] and r.data.tags["git_revision"] != "unknown"
        assert r.data.params["bench.points"] == "128"


def test_experiment_shows_changed_params_and_metrics(reproduced: Path):
    run([*DVC, "exp", "run", "-S", "eval.success_threshold=0.5", "-n", "loose-threshold"], reproduced)
    shown = json.loads(run([*DVC, "exp", "show", "--json"], reproduced).stdout)
    names = {e.get("name") for commit in shown for e in commit.get("experiments") or []}
    assert "loose-threshold" in names, shown
    diff = json.loads(run([*DVC, "metrics", "diff", "--json"], reproduced).stdout)
    changed = diff["metrics/eval.json"]
    assert any(k.startswith("identity.test.All.sr") for k in changed), changed
    _, runs = mlflow_runs(reproduced)
    evaluate = [r for r in runs if r.data.tags["stage"] == "evaluate"]
    thresholds = {r.data.params["eval.success_threshold"] for r in evaluate}
    assert {"0.02", "0.5"} <= thresholds
    assert "loose-threshold" in {r.data.tags["dvc_experiment"] for r in evaluate}
    run(["git", "checkout", "--", "params.yaml", "dvc.lock", "metrics"], reproduced)
    run([*DVC, "checkout"], reproduced)


def test_prefect_flow_runs_every_stage_through_dvc(reproduced: Path, prefect_harness):
    sys.path.insert(0, str(reproduced / "flows"))
    try:
        from pipeline import metrics_artifact_key, pipeline
    finally:
        sys.path.pop(0)
    from prefect.client.orchestration import get_client

    results = pipeline(overrides={"eval.success_threshold": 0.05}, workdir=str(reproduced), experiment_name="flow-exp")
    assert list(results) == stage_order()
    assert results["evaluate"]["oracle-quantized"]["test"]["All"]["sr"] == 1.0
    with get_client(sync_client=True) as client:
        keys = {a.key for a in client.read_artifacts()}
    assert {metrics_artifact_key(name) for name in stage_order()} <= keys
    client_ml, runs = mlflow_runs(reproduced)
    parents = [r for r in runs if r.data.tags["stage"] == "pipeline"]
    assert parents and parents[-1].data.params["eval.success_threshold"] == "0.05"
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    # only these were out of date (the release cards carry the evaluation's figures)
    assert {r.data.tags["stage"] for r in children} == {"evaluate", "release", "verify"}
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


def test_dvc_plots_show_draws_the_per_category_bars(reproduced: Path, tmp_path: Path):
    """``dvc plots show`` renders the per-category RMSE(T) and SCD CSVs (a series per method)
    and the bar and prediction PNGs of the evaluate stage."""
    plots = reproduced / "reports/plots"
    methods = load_params(reproduced / "params.yaml").eval.methods
    splits = ("test", "test_so3")
    for metric in ("rmse_t", "scd"):
        csvs = sorted(p.name for p in (plots / metric).glob("*.csv"))
        assert csvs == sorted(f"{split}-{m}.csv" for split in splits for m in methods)
        assert (plots / metric / "test-identity.csv").read_text().splitlines()[0] == f"category,{metric}"
    assert {p.name for p in plots.glob("*.png")} == {
        f"{split}-{kind}.png" for split in splits for kind in ("rmse_t", "scd", "predictions")
    }
    run([*DVC, "plots", "show", "-o", str(tmp_path / "html")], reproduced)
    html = (tmp_path / "html" / "index.html").read_text()
    assert "RMSE(T) per category" in html and "SCD per category" in html
    assert "test-oracle-quantized.csv" in html and "test-predictions.png" in html
