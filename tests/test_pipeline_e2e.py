"""The pipeline spine for real: DVC repro, its outputs, MLflow runs, plots, serving, a team remote.

Runs the registered stages on a small copy of the project (see ``conftest.FAST_SETTINGS``),
once per test run (``conftest.reproduced_template``); experiments and the Prefect flow are in
``test_pipeline_experiments.py``, killed stages in ``test_pipeline_kills.py``.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from assemlm.config import load_params
from assemlm.stages import STAGE_BY_NAME, stage_order

from .conftest import DVC, file_bytes, free_port, mlflow_runs, run, subprocess_env

pytestmark = pytest.mark.slow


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


def test_the_registered_model_serves_under_load_and_refuses_bad_requests(reproduced: Path):
    """``mlflow models serve`` of ``models:/assemlm@candidate``: a test step's pose, 4
    concurrent clients without an error, every bad request a 4xx, the server alive after."""
    from assemlm.bench.shards import read_split
    from assemlm.predict import inputs_from_samples
    from assemlm.serving import bad_requests, load_test, ping, post, request_body, served

    bench = reproduced / "data/bench"
    sample = read_split(bench, "test", columns=["sample_id"]).column("sample_id")[0].as_py()
    body = request_body(inputs_from_samples(bench, [sample]))
    port = free_port()
    with served("models:/assemlm@candidate", port, f"sqlite:///{reproduced / '.mlflow' / 'mlflow.db'}") as server:
        status, answer = post(port, body)
        assert status == 200, answer[-2000:]
        (pose,) = json.loads(answer)["predictions"]
        assert pose["id"] == sample and len(pose["pose9"]) == 9 and len(pose["transform"]) == 4
        result = load_test(server, port, body, concurrency=4, requests=8)
        assert result.errors == 0 and result.p50_s > 0
        good = json.loads(body)["inputs"][0]
        refused = {name: post(port, b, kind)[0] for name, (b, kind) in bad_requests(good).items()}
        assert all(400 <= code < 500 for code in refused.values()), refused
        assert ping(port)


def test_a_team_remote_round_trips_every_output(reproduced: Path, tmp_path: Path):
    """``dvc push`` to a shared remote (a directory here: what an NFS mount or an SSH/S3 URL
    is to DVC), a fresh ``git clone``, ``dvc pull``: every output back, byte for byte, and
    nothing left to reproduce."""
    remote = tmp_path / "team-remote"
    run([*DVC, "remote", "add", "-d", "team", str(remote)], reproduced)
    run(["git", "commit", "-q", "-am", "the team remote"], reproduced)
    run([*DVC, "push"], reproduced)
    clone = tmp_path / "clone"
    run(["git", "clone", "-q", str(reproduced), str(clone)], tmp_path)
    run([*DVC, "pull"], clone)
    for name in stage_order():
        for out in STAGE_BY_NAME[name].outs:
            assert file_bytes(clone / out) == file_bytes(reproduced / out), out
    assert "up to date" in run([*DVC, "status"], clone).stdout.lower()


def test_refused_params_under_dvc_repro_keep_the_last_good_outputs(reproduced: Path):
    """DVC removes a stage's outputs before its command runs unless they persist: the
    metrics persist, so a refused run (here an invalid ``bench.points``) loses nothing."""
    import re

    params = reproduced / "params.yaml"
    good = params.read_text()
    kept = {p: file_bytes(reproduced / p) for p in ("metrics/generate.json", "data/bench")}
    params.write_text(re.sub(r"(?m)^(  points:) \d+", r"\1 -5", good, count=1))
    try:
        proc = subprocess.run(
            [*DVC, "repro", "generate"], cwd=reproduced, env=subprocess_env(), capture_output=True, text=True
        )
    finally:
        params.write_text(good)
    assert proc.returncode != 0 and "bench.points" in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    assert {p: file_bytes(reproduced / p) for p in kept} == kept
