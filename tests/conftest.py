"""Shared fixtures: a throw-away project workspace (git + DVC) for end-to-end tests."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from assemlm.config import PROJECT_ROOT, write_overrides

#: Ends a test that pytest-timeout cannot stop, naming it (tests/watchdog.py).
pytest_plugins = ["tests.watchdog"]

SHARED_DATA = PROJECT_ROOT.parent / "shared" / "data"
#: Settings that make the end-to-end workspace fast but keep every stage real.
FAST_SETTINGS = {
    "assets.procedural.categories": ["peg_in_hole", "four_leg_table", "broken_box"],
    "assets.procedural.instances_per_category": 3,
    "assets.sources": [],
    "bench.points": 128,
    "bench.surface_samples": 2048,
    "bench.test_fraction": 0.5,
    "bench.workers": 1,
    "model.encoder_width": 16,
    "model.knn": 4,
    "warmup.batch_size": 2,
    "warmup.epochs": 1,
    "model.tokens_per_cloud": 2,
    "sft.epochs": 1,
    "sft.val_samples": 4,
    "sim.methods": ["identity", "oracle-quantized"],
    "sim.pictures": 1,
    "sim.trials": 1,
    "sim.tasks": ["insert_plug"],
    "sim.finetune.instances": 2,
    "sim.finetune.warmup_epochs": 1,
}


def subprocess_env(**extra: str) -> dict[str, str]:
    """The environment for CLI subprocesses: this venv's bin first, no inherited tracking URI."""
    env = {k: v for k, v in os.environ.items() if k not in ("MLFLOW_TRACKING_URI", "ASSEMLM_ROOT", "DVC_ROOT")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.update(extra)
    return env


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def accelerate_launch(stage: str, processes: int) -> list[str]:
    """``accelerate launch`` of ``assemlm <stage>`` on ``processes`` CPU processes (gloo)."""
    accelerate = Path(sys.executable).parent / "accelerate"
    return [
        str(accelerate),
        "launch",
        "--multi_gpu",
        "--num_processes",
        str(processes),
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "-m",
        "assemlm.cli",
        stage,
    ]


def run(cmd: list[str], cwd: Path, **extra: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=subprocess_env(**extra), capture_output=True, text=True)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc


def make_workspace(dest: Path, settings: dict | None = None) -> Path:
    """A copy of the project's pipeline files in ``dest`` as a fresh git + DVC repository."""
    for name in ("params.yaml", "dvc.yaml", "profiles", "flows", "src", "data/raw"):
        src = PROJECT_ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(src, dest / name)
    write_overrides(dest / "params.yaml", FAST_SETTINGS | (settings or {}))
    (dest / ".gitignore").write_text("/.mlflow/\n/.prefect/\n")
    run(["git", "init", "-q", "-b", "main"], dest)
    run(["git", "config", "user.email", "ci@example.invalid"], dest)
    run(["git", "config", "user.name", "ci"], dest)
    run([sys.executable, "-m", "dvc", "init", "-q"], dest)
    run([sys.executable, "-m", "dvc", "config", "core.analytics", "false"], dest)
    run([sys.executable, "-m", "dvc", "config", "core.check_update", "false"], dest)
    run(["git", "add", "-A"], dest)
    run(["git", "commit", "-q", "-m", "workspace"], dest)
    return dest


@pytest.fixture(autouse=True)
def _cli_environment_kept(monkeypatch):
    """What ``assemlm`` run in-process (``cli.main``) exports for its children (verbosity,
    ``--allow-empty``, ``--max-rejected``), and the tracking URI that a test's own
    ``mlflow.set_tracking_uri`` exports, are put back after each test, so that no later test
    inherits them."""
    from assemlm.emptiness import ALLOW_EMPTY_ENV, MAX_REJECTED_ENV
    from assemlm.log import QUIET_ENVIRONMENT, VERBOSITY_ENV

    for name in (VERBOSITY_ENV, ALLOW_EMPTY_ENV, MAX_REJECTED_ENV, "MLFLOW_TRACKING_URI", *QUIET_ENVIRONMENT):
        monkeypatch.setenv(name, os.environ.get(name, ""))
        if not os.environ[name]:
            monkeypatch.delenv(name)


DVC = [sys.executable, "-m", "dvc"]


def mlflow_runs(workspace: Path):
    """The workspace's MLflow client and every run of its ``assemlm`` experiment."""
    import mlflow

    client = mlflow.tracking.MlflowClient(f"sqlite:///{workspace / '.mlflow' / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("assemlm")
    return client, client.search_runs([experiment.experiment_id], max_results=1000)


def file_bytes(path: Path) -> dict[str, bytes]:
    """Every file under ``path`` (or ``path`` itself) by its relative name."""
    if path.is_file():
        return {path.name: path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


#: The end-to-end files (tests/test_pipeline_*.py) share one reproduced workspace: this one
#: builds it and runs first, the others run last, so that no xdist worker waits idle for it
#: (the Makefile keeps this order with ``--no-loadscope-reorder``).
REPRODUCES_FIRST = "test_pipeline_e2e.py"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        name = item.path.name
        return 0 if name == REPRODUCES_FIRST else 2 if name.startswith("test_pipeline_") else 1

    items.sort(key=rank)  # stable: the order within each file is kept


def built_once(tmp_path_factory, name: str, build: Callable[[Path], None]) -> Path:
    """The directory ``name`` made by ``build(path)`` once per run and shared read-only: the
    first xdist worker to ask builds it under the run's shared temporary root (a ``.done``
    marker beside it says it is whole), the others wait on a file lock."""
    from filelock import FileLock

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # shared by the run's workers
    path, done = root / name, root / f"{name}.done"
    with FileLock(str(root / f"{name}.lock")):
        if not done.is_file():
            shutil.rmtree(path, ignore_errors=True)
            path.mkdir()
            build(path)
            done.touch()
    return path


def _reproduce(template: Path) -> None:
    make_workspace(template)
    run([*DVC, "repro"], template)
    run(["git", "add", "-A"], template)
    run(["git", "commit", "-q", "-m", "reproduced"], template)


@pytest.fixture(scope="session")
def reproduced_template(tmp_path_factory) -> Path:
    """The end-to-end workspace after ``dvc repro``, committed (:func:`built_once`).
    Read-only: tests take a copy (:func:`reproduced`)."""
    return built_once(tmp_path_factory, "reproduced-template", _reproduce)


@pytest.fixture(scope="module")
def reproduced(reproduced_template: Path, tmp_path_factory) -> Path:
    """A module's own copy of the reproduced workspace (git, DVC cache and MLflow store
    included; the store's artifact location stays the template's, where runs of the copies
    log their artifacts side by side under their own run ids)."""
    copy = tmp_path_factory.mktemp("reproduced") / "workspace"
    shutil.copytree(reproduced_template, copy, symlinks=True)
    return copy


#: The variable that points Prefect clients (and ``generate``'s fan-out) at a server.
PREFECT_API_URL = "PREFECT_API_URL"


@pytest.fixture(scope="session", autouse=True)
def prefect_harness():
    """One Prefect server per test worker (Prefect's test harness, on a temporary database)
    that every flow and fan-out of the run reports to, in this process and in the CLI
    subprocesses the tests start (its URL exported in ``PREFECT_API_URL``): without one, every
    ``generate`` starts a temporary server of its own (7 to 16 s here). The kill tests
    (``test_pipeline_kills.py``) run their stages without it, as ``dvc repro`` runs on a
    user's machine, so that the temporary server is killed with a killed ``generate``."""
    from prefect.settings import get_current_settings
    from prefect.testing.utilities import prefect_test_harness

    previous = os.environ.get(PREFECT_API_URL)
    with prefect_test_harness(server_startup_timeout=120):
        os.environ[PREFECT_API_URL] = str(get_current_settings().api.url)
        try:
            yield
        finally:
            if previous is None:
                os.environ.pop(PREFECT_API_URL, None)
            else:
                os.environ[PREFECT_API_URL] = previous


os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")


@pytest.fixture(scope="session")
def assets(tmp_path_factory) -> Path:
    """One small asset store (:mod:`tests.bench.small`), built once per run (:func:`built_once`)
    and shared read-only."""
    from assemlm.assets.ingest import ingest
    from tests.bench.small import small_params

    return built_once(tmp_path_factory, "assets", lambda out: ingest(small_params(), out, progress=False))


@pytest.fixture(scope="session")
def bench(assets: Path, tmp_path_factory) -> Path:
    """One small AssemBench generated from ``assets``, built once per run (:func:`built_once`;
    shared read-only: tests that change things copy it)."""
    from assemlm.bench.generate import generate
    from tests.bench.small import small_params

    def build(out: Path) -> None:
        generate(small_params(), assets, out / "bench", progress=False)

    return built_once(tmp_path_factory, "bench", build) / "bench"
