"""MLflow and Prefect on PostgreSQL (Debian's server, a cluster of the test's own): the
stages' runs land in Postgres tables, the fan-out's flow and task runs too.

Skipped, with the reason, where no PostgreSQL server is installed (``.ci/run`` installs
Debian's ``postgresql`` package where it can)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from assemlm.postgres import Cluster, PostgresError, server_bin

from .conftest import free_port, make_workspace, run, subprocess_env

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    try:
        server_bin()
    except PostgresError as exc:
        pytest.skip(str(exc))
    # under /tmp itself: the server user must reach the folder (pytest's tmp dirs are 0700)
    root = Path(tempfile.mkdtemp(prefix="assemlm-pg-"))
    root.chmod(0o755)
    pg = Cluster(root / "pg", free_port())
    pg.start()
    for name in ("mlflow", "prefect"):
        pg.create_database(name)
    yield pg
    pg.stop()
    shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def small_workspace(tmp_path_factory) -> Path:
    return make_workspace(tmp_path_factory.mktemp("pg-workspace"))


def test_the_cluster_is_real_and_restartable(cluster: Cluster):
    assert cluster.psql("SELECT version()").startswith("PostgreSQL ")
    assert cluster.psql("SHOW listen_addresses").strip() == "127.0.0.1"
    cluster.start()  # already running: a no-op
    assert cluster.running()


def test_stage_runs_are_tracked_in_postgres(cluster: Cluster, small_workspace: Path):
    import mlflow

    uri = cluster.url("mlflow")
    run(["assemlm", "ingest"], small_workspace, MLFLOW_TRACKING_URI=uri)
    client = mlflow.tracking.MlflowClient(uri)
    experiment = client.get_experiment_by_name("assemlm")
    runs = client.search_runs([experiment.experiment_id])
    ingest_runs = [r for r in runs if r.data.tags.get("stage") == "ingest"]
    metrics = json.loads((small_workspace / "metrics/ingest.json").read_text())
    assert ingest_runs and ingest_runs[0].data.metrics["objects_accepted"] == metrics["objects_accepted"]
    # the rows are Postgres rows, not a SQLite file beside the workspace
    assert int(cluster.psql("SELECT count(*) FROM runs", database="mlflow")) >= 1
    assert not (small_workspace / ".mlflow" / "mlflow.db").exists()


def test_the_generate_fan_out_reports_to_a_prefect_server_on_postgres(cluster: Cluster, small_workspace: Path):
    port = free_port()
    env = subprocess_env(
        PREFECT_API_DATABASE_CONNECTION_URL=cluster.url("prefect", driver="asyncpg"),
        PREFECT_HOME=str(small_workspace / ".prefect"),
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
    )
    server = subprocess.Popen(
        [str(Path(sys.executable).parent / "prefect"), "server", "start", "--host", "127.0.0.1", "--port", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    api = f"http://127.0.0.1:{port}/api"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                urllib.request.urlopen(f"{api}/health", timeout=2)
                break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, "the Prefect server did not start"
                time.sleep(0.5)
        if not (small_workspace / "data/assets").exists():
            run(["assemlm", "ingest"], small_workspace, MLFLOW_TRACKING_URI=cluster.url("mlflow"))
        run(["assemlm", "generate"], small_workspace, PREFECT_API_URL=api, MLFLOW_TRACKING_URI=cluster.url("mlflow"))
        completed = cluster.psql(
            "SELECT count(*) FROM flow_run WHERE name IS NOT NULL AND state_type = 'COMPLETED'", database="prefect"
        )
        tasks = cluster.psql("SELECT count(*) FROM task_run WHERE state_type = 'COMPLETED'", database="prefect")
        shards = json.loads((small_workspace / "data/bench/manifest.json").read_text())["shards"]
        assert int(completed) >= 1 and int(tasks) >= len(shards) > 0
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
