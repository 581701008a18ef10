"""The pipeline spine for real: DVC repro, experiments, MLflow runs and the Prefect flow.

Runs the registered stages on a small copy of the project (see ``conftest.FAST_SETTINGS``).
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from assemlm.config import load_params
from assemlm.stages import STAGE_BY_NAME, stage_order

from .conftest import free_port, run, subprocess_env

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


#: (stage, how it is killed, the window in seconds after its start that the kill lands in,
#: the outputs that the rerun must give again; none: the stage's own test kills and resumes
#: it, here its outputs are only put back). Loss curves: the same steps, losses within
#: float32 rounding of a resume (tests/training/test_*_stage.py check it exactly).
KILLS = (
    ("ingest", "kill -9 supervisor", (2.0, 4.0), ("data/assets",)),  # 6.5 s alone, writing from 4.5 s
    ("generate", "kill -9 stage", (3.0, 8.0), ()),  # tests/bench/test_generate.py
    ("warmup", "SIGTERM supervisor", (4.0, 9.0), ()),  # tests/training/test_warmup_stage.py
    ("sft", "SIGINT supervisor", (6.0, 14.0), ()),  # tests/training/test_sft_stage.py
    ("evaluate", "kill -9 supervisor", (4.0, 10.0), ("reports/eval/tables.json",)),
    ("verify", "kill -9 stage", (4.0, 10.0), ("reports/verify/tables.json",)),
    ("twin", "SIGTERM supervisor", (4.0, 12.0), ()),  # tests/twin/test_stage.py
)


def file_bytes(path: Path) -> dict[str, bytes]:
    """Every file under ``path`` (or ``path`` itself) by its relative name."""
    if path.is_file():
        return {path.name: path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def without_wall_times(table):
    if isinstance(table, dict):
        return {k: without_wall_times(v) for k, v in table.items() if k != "wall_s"}
    return table


def same_outputs(out: str, before: Path, after: Path) -> None:
    if out.endswith("history.json"):
        first, second = (json.loads(p.read_text())["history"] for p in (before, after))
        assert [r["step"] for r in first] == [r["step"] for r in second], out
        assert max(abs(a["loss"] - b["loss"]) for a, b in zip(first, second)) <= 1e-5, out
        return
    if out.endswith(".json"):  # a table: the same but for the wall times it records
        assert without_wall_times(json.loads(before.read_text())) == without_wall_times(json.loads(after.read_text()))
        return
    first, second = file_bytes(before), file_bytes(after)
    assert sorted(first) == sorted(second), out
    assert [k for k in first if first[k] != second[k]] == [], f"{out}: these differ after the kill and rerun"


@pytest.mark.parametrize("stage, how, window, compared", KILLS, ids=[k[0] for k in KILLS])
def test_a_killed_stage_leaves_no_process_and_its_rerun_gives_the_same_outputs(
    reproduced: Path, tmp_path: Path, stage: str, how: str, window: tuple[float, float], compared: tuple[str, ...]
):
    """The real CLI (``assemlm <stage>``, as dvc.yaml calls it) with its outputs moved aside,
    killed at a random point of its run: nothing it started is left running, and a rerun
    gives again what the uninterrupted ``dvc repro`` gave."""
    from assemlm.supervise import descendants

    from .test_supervise import marked, wait_until

    reference = tmp_path / "reference"
    for out in STAGE_BY_NAME[stage].outs:
        if (reproduced / out).exists():
            (reference / out).parent.mkdir(parents=True, exist_ok=True)
            (reproduced / out).rename(reference / out)
    token = uuid.uuid4().hex
    env = subprocess_env(ASSEMLM_KILL_TEST=token)
    proc = subprocess.Popen(
        ["assemlm", stage], cwd=reproduced, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    delay = random.Random(f"kill-{stage}").uniform(*window)
    time.sleep(delay)
    assert proc.poll() is None, f"{stage} ended within {delay:.1f} s: the kill window is too late"
    sig = {"kill": signal.SIGKILL, "SIGTERM": signal.SIGTERM, "SIGINT": signal.SIGINT}[how.split()[0]]
    target = proc.pid
    if how.endswith("stage"):
        target = next(pid for pid in descendants(proc.pid) if os.getpgid(pid) == pid)
    os.kill(target, sig)
    assert proc.wait(timeout=60) != 0
    assert wait_until(lambda: not marked(token), 20), f"{stage}: left running: {marked(token)}"
    if not compared:
        for out in STAGE_BY_NAME[stage].outs:
            shutil.rmtree(reproduced / out, ignore_errors=True)
            if (reference / out).exists():
                (reference / out).rename(reproduced / out)
        return
    run(["assemlm", stage], reproduced)
    for out in compared:
        same_outputs(out, reference / out, reproduced / out)
    run([*DVC, "commit", "-f", stage], reproduced)  # the workspace's lock follows the rerun
