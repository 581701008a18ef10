"""The AssemLM pipeline as a Prefect flow, built from the stage registry.

One task per registered stage, in dependency order, each running
``dvc repro --single-item <stage>`` in the workspace so that ``dvc.lock`` stays true and
DVC skips stages that are up to date. Settings overrides (a profile and/or
``{"sft.lr": 1e-4}``) are validated, written into ``params.yaml`` as ``dvc exp run -S`` would,
and the finished run is saved as a DVC experiment (``dvc exp save``). The flow is the parent
MLflow run of the stage runs; each task publishes a table artifact of its metrics.

Run locally:      python flows/pipeline.py --profile tiny -S eval.success_threshold=0.05
Deployments:      prefect.yaml ('assemlm-pipeline/tiny', 'assemlm-pipeline/paper')
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_table_artifact
from prefect.runtime import flow_run

from assemlm import tracking
from assemlm.config import flatten, profile_overrides, write_overrides
from assemlm.stages import STAGE_BY_NAME, load_stage_params, stage_order

DEFAULT_WORKDIR = Path(__file__).resolve().parents[1]


def _env(parent_run_id: str) -> dict[str, str]:
    """The stage subprocess environment: this interpreter's bin first (dvc, assemlm), the
    workspace, the parent MLflow run (and the DVC experiment the runs are saved as, when the
    flow sets one)."""
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env[tracking.PARENT_RUN_ENV] = parent_run_id
    return env


def _dvc(args: list[str], workdir: Path, env: dict[str, str]) -> str:
    """Run a DVC command; its output goes to the task log; a failure raises with the output."""
    proc = subprocess.run([sys.executable, "-m", "dvc", *args], cwd=workdir, env=env, capture_output=True, text=True)
    output = proc.stdout + proc.stderr
    if proc.returncode != 0:
        raise RuntimeError(f"`dvc {' '.join(args)}` failed in {workdir} (exit {proc.returncode}):\n{output}")
    return output


def metrics_artifact_key(stage: str) -> str:
    """The Prefect artifact key of a stage's metrics table (keys allow lowercase letters,
    digits and dashes only)."""
    return f"{stage.replace('_', '-')}-metrics"


@contextmanager
def _dvc_experiment(name: str | None) -> Iterator[None]:
    """``$DVC_EXP_NAME`` set to ``name`` while the runs last (what ``dvc exp run`` sets, read by
    :func:`assemlm.tracking.run_tags`), so that the pipeline run and the stage runs carry the
    experiment they are saved as; ``None``: the workspace, as it was."""
    before = os.environ.get("DVC_EXP_NAME")
    if name:
        os.environ["DVC_EXP_NAME"] = name
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("DVC_EXP_NAME", None)
        else:
            os.environ["DVC_EXP_NAME"] = before


@task(task_run_name="{stage}")
def run_stage(stage: str, workdir: str, parent_run_id: str) -> dict[str, Any]:
    """``dvc repro --single-item <stage>``, then a table artifact of the stage's metrics."""
    logger = get_run_logger()
    root = Path(workdir)
    logger.info(_dvc(["repro", "--single-item", stage], root, _env(parent_run_id)))
    metrics = json.loads((root / STAGE_BY_NAME[stage].metrics).read_text())
    create_table_artifact(
        key=metrics_artifact_key(stage),
        table=[{"metric": k, "value": v} for k, v in flatten(metrics).items()],
        description=f"`{STAGE_BY_NAME[stage].metrics}` after stage `{stage}`",
    )
    return metrics


@flow(name="assemlm-pipeline", log_prints=True)
def pipeline(
    profile: str = "tiny",
    overrides: dict[str, Any] | None = None,
    workdir: str | None = None,
    experiment_name: str | None = None,
    stages: list[str] | None = None,
) -> dict[str, Any]:
    """Run every registered stage (or only ``stages``, in pipeline order, over the outputs
    already there: the twin reads only code) through DVC; returns ``{stage: metrics}``.

    ``profile``: ``tiny`` (params.yaml as it is) or a file in ``profiles/``;
    ``overrides``: dotted settings applied on top (e.g. ``{"sft.lr": 1e-4}``);
    ``experiment_name``: the DVC experiment to save when settings were changed.
    """
    root = Path(workdir or os.environ.get("ASSEMLM_ROOT") or DEFAULT_WORKDIR).resolve()
    changes = profile_overrides(profile, root) | (overrides or {})
    params = load_stage_params(root / "params.yaml", overrides=changes)  # fails before anything runs
    unknown = sorted(set(stages or ()) - set(STAGE_BY_NAME))
    if unknown:
        raise ValueError(f"stages: no stage {unknown} (registered: {stage_order()})")
    exp_name = (experiment_name or f"prefect-{flow_run.get_name() or 'run'}") if changes else None
    if changes:
        write_overrides(root / "params.yaml", changes)
    with _dvc_experiment(exp_name), tracking.tracked_run("pipeline", params, root) as parent:
        run_id = parent.info.run_id
        results: dict[str, Any] = {}
        previous = None
        for name in (n for n in stage_order() if stages is None or n in stages):
            future = run_stage.with_options(
                retries=params.orchestration.retries,
                retry_delay_seconds=params.orchestration.retry_delay_s,
            ).submit(name, str(root), run_id, wait_for=[previous] if previous else None)
            results[name] = future.result()
            previous = future
        tracking.log_metrics({f"{k}": v for k, v in results.items()}, run_id=run_id)
    if exp_name:
        _dvc(["exp", "save", "--force", "--name", exp_name], root, _env(run_id))
        print(f"saved DVC experiment {exp_name}")
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description="Run the AssemLM pipeline flow once, locally.")
    parser.add_argument("--profile", default="tiny")
    parser.add_argument("-S", "--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--workdir")
    parser.add_argument("--experiment-name")
    parser.add_argument("--stage", action="append", dest="stages", help="run only this stage (repeatable)")
    args = parser.parse_args()
    from assemlm.cli import parse_override

    overrides = dict(parse_override(o) for o in args.set)
    pipeline(args.profile, overrides or None, args.workdir, args.experiment_name, args.stages)


if __name__ == "__main__":
    main()
