"""``assemlm compare``: the MLflow runs of this workspace side by side, showing only the params
and metrics that differ between them (what the MLflow UI's compare page shows, in a terminal).

    assemlm compare [--stage evaluate] [--last 5] [--run RUN_ID ...] [--metrics REGEX]
                    [--params params.yaml] [--json]
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

DEFAULT_LAST = 5


@dataclass
class RunRow:
    """One run: its id, name, stage tag, DVC experiment tag, start time (ms), params, metrics."""

    run_id: str
    name: str
    stage: str
    dvc_experiment: str
    start_ms: int
    params: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)


def differing(rows: list[RunRow], metrics_pattern: str | None = None) -> tuple[list[str], list[str]]:
    """The param keys and metric keys (sorted) whose values are not the same in every run (a
    key missing from some run counts as differing); metrics filtered by ``metrics_pattern``
    (a regular expression searched in the key) when given."""

    def keys_that_differ(maps: list[dict[str, Any]]) -> list[str]:
        keys = set().union(*maps) if maps else set()
        return sorted(k for k in keys if len({repr(m.get(k)) for m in maps}) > 1)

    params = keys_that_differ([r.params for r in rows])
    metrics = keys_that_differ([r.metrics for r in rows])
    if metrics_pattern:
        pattern = re.compile(metrics_pattern)
        metrics = [m for m in metrics if pattern.search(m)]
    return params, metrics


def load_runs(tracking_uri: str, experiment: str, stage: str | None, last: int, run_ids: list[str]) -> list[RunRow]:
    """The runs to compare: ``run_ids`` if given, else the ``last`` most recent runs of
    ``experiment`` (with tag ``stage`` when given), oldest first."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    if run_ids:
        runs = [client.get_run(run_id) for run_id in run_ids]
    else:
        found = client.get_experiment_by_name(experiment)
        if found is None:
            raise ValueError(f"no MLflow experiment {experiment!r} at {tracking_uri}: run a stage first")
        query = f"tags.stage = '{stage}'" if stage else ""
        runs = client.search_runs(
            [found.experiment_id], filter_string=query, max_results=last, order_by=["attributes.start_time DESC"]
        )
    rows = [
        RunRow(
            run_id=r.info.run_id,
            name=r.info.run_name or "",
            stage=r.data.tags.get("stage", ""),
            dvc_experiment=r.data.tags.get("dvc_experiment", ""),
            start_ms=int(r.info.start_time or 0),
            params=dict(r.data.params),
            metrics=dict(r.data.metrics),
        )
        for r in runs
    ]
    return sorted(rows, key=lambda r: r.start_ms)


def comparison(rows: list[RunRow], metrics_pattern: str | None = None) -> dict[str, Any]:
    """JSON-able: per run its ids and the differing params and metrics."""
    params, metrics = differing(rows, metrics_pattern)
    return {
        "params": params,
        "metrics": metrics,
        "runs": [
            {
                "run_id": r.run_id,
                "name": r.name,
                "stage": r.stage,
                "dvc_experiment": r.dvc_experiment,
                "params": {k: r.params.get(k) for k in params},
                "metrics": {k: r.metrics.get(k) for k in metrics},
            }
            for r in rows
        ],
    }


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def print_table(result: dict[str, Any], console: Console) -> None:
    """One column per run (oldest first), one row per differing param, then metric."""
    table = Table(title=f"{len(result['runs'])} MLflow runs: the params and metrics that differ")
    table.add_column("key", overflow="fold", min_width=24)
    for run in result["runs"]:
        table.add_column(
            f"{run['name']} {run['run_id'][:8]}\n{run['stage']} / {run['dvc_experiment']}", justify="right"
        )
    for key in result["params"]:
        table.add_row(f"[cyan]{key}[/cyan]", *(_cell(run["params"][key]) for run in result["runs"]))
    for key in result["metrics"]:
        table.add_row(f"[green]{key}[/green]", *(_cell(run["metrics"][key]) for run in result["runs"]))
    console.print(table)
    if not result["params"] and not result["metrics"]:
        console.print("the runs agree on every param and metric")


def cmd_compare(args: argparse.Namespace) -> int:
    from assemlm.config import load_params
    from assemlm.tracking import tracking_uri
    from assemlm.workspace import workspace_root

    params_path = Path(args.params).resolve()
    params = load_params(params_path)
    uri = tracking_uri(params, workspace_root(params_path.parent))
    rows = load_runs(uri, params.tracking.experiment, args.stage, args.last, args.run)
    if len(rows) < 2:
        raise ValueError(f"{len(rows)} run(s) found at {uri} (stage {args.stage or 'any'}): nothing to compare")
    result = comparison(rows, args.metrics)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_table(result, Console())
    return 0


def add_compare_command(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--params", default="params.yaml", help="settings file (tracking URI, experiment)")
    parser.add_argument("--stage", help="only runs of this stage (tag `stage`), e.g. evaluate or pipeline")
    parser.add_argument("--last", type=int, default=DEFAULT_LAST, help="the most recent N runs (default 5)")
    parser.add_argument("--run", action="append", default=[], metavar="RUN_ID", help="compare these runs")
    parser.add_argument("--metrics", metavar="REGEX", help="only metrics whose key matches")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.set_defaults(func=cmd_compare)
