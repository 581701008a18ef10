"""MLflow helpers: the one place that knows the tracking URI, the experiment and the run tags.

Tracking URI: ``$MLFLOW_TRACKING_URI`` when set, else ``tracking.uri`` from params, else an
absolute SQLite file ``<workspace>/.mlflow/mlflow.db`` with artifacts in ``.mlflow/artifacts``.
Run ids cross process boundaries explicitly through ``$ASSEMLM_PARENT_RUN_ID``.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from assemlm.config import Params, flatten, params_hash
from assemlm.workspace import git_revision

PARENT_RUN_ENV = "ASSEMLM_PARENT_RUN_ID"
MLFLOW_DIR = ".mlflow"
SYSTEM_METRICS_INTERVAL_S = 2.0


def tracking_uri(params: Params, root: Path) -> str:
    """The absolute tracking URI for this workspace."""
    if os.environ.get("MLFLOW_TRACKING_URI"):
        return os.environ["MLFLOW_TRACKING_URI"]
    if params.tracking.uri:
        return params.tracking.uri
    return f"sqlite:///{(root / MLFLOW_DIR / 'mlflow.db').resolve()}"


def _experiment_id(params: Params, root: Path) -> str:
    import mlflow

    uri = tracking_uri(params, root)
    if uri.startswith("sqlite:///"):
        (root / MLFLOW_DIR).mkdir(parents=True, exist_ok=True)
    exported = os.environ.get("MLFLOW_TRACKING_URI")
    mlflow.set_tracking_uri(uri)
    # MLflow also exports the URI to os.environ, where tracking_uri() would take it for the
    # user's: a later run in this process for another workspace would log to this one's store.
    if exported is None:
        os.environ.pop("MLFLOW_TRACKING_URI", None)
    else:
        os.environ["MLFLOW_TRACKING_URI"] = exported
    name = params.tracking.experiment
    experiment = mlflow.get_experiment_by_name(name)
    if experiment is not None:
        return experiment.experiment_id
    artifacts = None
    if uri.startswith("sqlite:///"):
        artifacts = (root / MLFLOW_DIR / "artifacts").resolve().as_uri()
    return mlflow.create_experiment(name, artifact_location=artifacts)


def run_tags(stage: str, params: Params, root: Path) -> dict[str, str]:
    """Tags every run carries: stage, git revision, params hash, DVC experiment name."""
    return {
        "stage": stage,
        "git_revision": git_revision(root),
        "params_hash": params_hash(params),
        "dvc_experiment": os.environ.get("DVC_EXP_NAME", "workspace"),
    }


def loggable_params(params: Params) -> dict[str, str]:
    """Every setting as a flat ``{"bench.points": "256"}`` mapping for ``mlflow.log_params``."""
    return {k: str(v) for k, v in flatten(params.model_dump(mode="json")).items()}


def numeric_metrics(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """Finite numbers of a nested metrics mapping, keys joined by ``.``."""
    out: dict[str, float] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(numeric_metrics(value, f"{name}."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            if math.isfinite(value):
                out[name.replace(" ", "_")] = float(value)
    return out


@contextmanager
def tracked_run(
    stage: str, params: Params, root: Path, parent_run_id: str | None = None, system_metrics: bool = False
) -> Iterator[Any]:
    """An MLflow run for one stage (or a pipeline), child of ``parent_run_id`` or of
    ``$ASSEMLM_PARENT_RUN_ID`` when set; logs every setting and the standard tags, and with
    ``system_metrics`` CPU, memory (and GPU where present) every few seconds."""
    import mlflow

    if system_metrics:
        mlflow.set_system_metrics_sampling_interval(SYSTEM_METRICS_INTERVAL_S)
        mlflow.set_system_metrics_samples_before_logging(1)

    experiment_id = _experiment_id(params, root)
    parent = parent_run_id or os.environ.get(PARENT_RUN_ENV) or None
    with mlflow.start_run(
        experiment_id=experiment_id,
        run_name=stage,
        tags=run_tags(stage, params, root),
        parent_run_id=parent,
        nested=parent is not None,
        log_system_metrics=system_metrics,
    ) as run:
        mlflow.log_params(loggable_params(params))
        yield run


def log_metrics(metrics: Mapping[str, Any], run_id: str | None = None) -> None:
    """Log the numeric leaves of ``metrics`` to the active run (or to ``run_id``)."""
    import mlflow

    values = numeric_metrics(metrics)
    if run_id is None:
        mlflow.log_metrics(values)
    else:
        now_ms = int(time.time() * 1000)
        mlflow.tracking.MlflowClient().log_batch(
            run_id, metrics=[mlflow.entities.Metric(k, v, now_ms, 0) for k, v in values.items()]
        )
