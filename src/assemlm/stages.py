"""The stage registry: each pipeline stage is defined once here.

``assemlm <stage>`` runs a stage, ``dvc.yaml`` is generated from this registry
(``assemlm dvc-yaml``), and the Prefect flow builds one task per stage from it. A stage that
is not built is not registered.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from assemlm.config import (
    GENERATE_SETTINGS,
    RELEASE_SETTINGS,
    SFT_SETTINGS,
    TWIN_SETTINGS,
    VERIFY_SETTINGS,
    WARMUP_SETTINGS,
    Params,
    load_params,
    settings_error,
)
from assemlm.fileio import write_json_atomic
from assemlm.registry import unknown_names

#: ``run(params, workdir) -> metrics``: writes the stage's outs under ``workdir``; the returned
#: metrics are written to the stage's metrics file and logged to MLflow by :func:`run_stage`.
StageFunction = Callable[[Params, Path], dict[str, Any]]


@dataclass(frozen=True)
class Stage:
    name: str
    function: str  # "module:function", imported only when the stage runs
    description: str
    params: tuple[str, ...]  # dotted params.yaml keys the stage reads
    deps: tuple[str, ...]  # files/folders (code included) whose change reruns the stage
    outs: tuple[str, ...]  # cached outputs (folders of shards)
    #: A small JSON file, not cached, written atomically by :func:`run_stage` and kept by DVC
    #: before the stage runs (``persist``): a run that fails or refuses its input leaves the
    #: last good metrics in place.
    metrics: str
    plots: tuple[str, ...] = field(default=())
    #: DVC keeps these outs before rerunning the stage (``persist``): the stage resumes or
    #: clears them itself.
    persist: bool = False
    #: Log CPU/GPU/memory use to the MLflow run (MLflow system metrics; training stages).
    system_metrics: bool = False

    def load(self) -> StageFunction:
        module, _, attr = self.function.partition(":")
        return getattr(importlib.import_module(module), attr)


_WARMUP_DEPS = (
    "data/bench",
    "src/assemlm/training",
    "src/assemlm/model",
    "src/assemlm/geometry",
    "src/assemlm/bench/shards.py",
    "src/assemlm/bench/loaders.py",
    "src/assemlm/steps.py",
    "src/assemlm/seeding.py",
)


def _warmup_stage(name: str, function: str, encoder_keys: tuple[str, ...], description: str) -> Stage:
    """A warm-up training stage writing ``models/<name>``."""
    return Stage(
        name=name,
        function=f"assemlm.training.warmup:{function}",
        description=description,
        params=(*WARMUP_SETTINGS[:1], *encoder_keys, *WARMUP_SETTINGS[1:]),  # seed, the encoder, the rest
        deps=_WARMUP_DEPS,
        outs=(f"models/{name}",),
        metrics=f"metrics/{name}.json",
        persist=True,
        system_metrics=True,
    )


_SFT_DEPS = ("models/warmup", "models/warmup_dgcnn", *_WARMUP_DEPS)


def _sft_stage(name: str, function: str, out: str, description: str) -> Stage:
    return Stage(
        name=name,
        function=f"assemlm.training.sft:{function}",
        description=description,
        params=SFT_SETTINGS,
        deps=_SFT_DEPS,
        outs=(out,),
        metrics=f"metrics/{name}.json",
        persist=True,
        system_metrics=True,
    )


STAGES: tuple[Stage, ...] = (
    Stage(
        name="ingest",
        function="assemlm.assets.ingest:run_stage",
        description="Build the asset store (canonical frame) from the configured sources.",
        params=("seed", "assets"),
        deps=(
            "data/raw",
            "src/assemlm/assets",
            "src/assemlm/geometry",
            "src/assemlm/seeding.py",
            "src/assemlm/registry.py",
        ),
        outs=("data/assets",),
        metrics="metrics/ingest.json",
    ),
    Stage(
        name="generate",
        function="assemlm.bench.generate:run_stage",
        description="AssemBench steps: order, clouds, labels, manuals, instructions -> Parquet shards.",
        params=GENERATE_SETTINGS,
        deps=(
            "data/assets",
            "src/assemlm/bench",
            "src/assemlm/geometry",
            "src/assemlm/assets/store.py",
            "src/assemlm/seeding.py",
        ),
        outs=("data/bench",),
        metrics="metrics/generate.json",
        persist=True,
    ),
    _warmup_stage(
        "warmup",
        "run_stage",
        ("model.encoder",),
        "Geometry warm-up: point encoder + pose head on the train clouds (resumes after a kill).",
    ),
    _warmup_stage(
        "warmup_dgcnn",
        "run_dgcnn_stage",
        (),
        "The same warm-up with the plain DGCNN encoder (the w/o-equivariance ablation).",
    ),
    _sft_stage(
        "sft",
        "run_stage",
        "models/sft",
        "SFT of AssemLM on the pose tokens (resumes after a kill); registers the MLflow candidate.",
    ),
    _sft_stage(
        "sft_ablations",
        "run_ablations_stage",
        "models/sft_ablations",
        "The SFT ablation models listed in sft.ablations (none in the tiny profile).",
    ),
    Stage(
        name="evaluate",
        function="assemlm.eval.evaluate:run_stage",
        description="Metric tables (DESIGN 6) of every method in eval.methods on the test split.",
        params=(
            "seed",
            "pose",
            "eval",
            "model.decoding",
            "model.expected_value_decoding",
            "sft.manual_style",
            "sft.instruction",
            "sft.registered_model",
        ),
        deps=(
            "data/bench",
            "models/warmup",
            "models/warmup_dgcnn",
            "models/sft",
            "models/sft_ablations",
            "src/assemlm/eval",
            "src/assemlm/model",
            "src/assemlm/steps.py",
            "src/assemlm/geometry",
            "src/assemlm/bench/shards.py",
        ),
        outs=("reports/eval",),
        metrics="metrics/eval.json",
        plots=("reports/plots",),
    ),
    Stage(
        name="release",
        function="assemlm.release:run_stage",
        description="The trained models as released models, each with its model card (README.md) and release.json.",
        params=(*RELEASE_SETTINGS, "eval.methods"),
        deps=(
            "data/bench",
            "models/warmup",
            "models/sft",
            "reports/eval",
            "metrics/warmup.json",
            "metrics/sft.json",
            "src/assemlm/release.py",
            "src/assemlm/bench/shards.py",
        ),
        outs=("models/release",),
        metrics="metrics/release.json",
    ),
    Stage(
        name="verify",
        function="assemlm.sim.verify:run_stage",
        description="Physical verification (DESIGN 12): every evaluated pose checked in pybullet; physics SR "
        "beside geometric SR.",
        params=VERIFY_SETTINGS,
        deps=(
            "reports/eval",
            "data/bench",
            "data/assets",
            "src/assemlm/sim",
            "src/assemlm/geometry",
            "src/assemlm/bench/shards.py",
            "src/assemlm/assets/store.py",
        ),
        # The decomposition cache (data/sim) is kept between runs; verify rewrites its reports.
        outs=("reports/verify", "data/sim"),
        metrics="metrics/verify.json",
        plots=("reports/verify_plots",),
        persist=True,
    ),
    Stage(
        name="finetune",
        function="assemlm.twin.finetune:run_stage",
        description="The trained models fine-tuned on each real task's own generated data (sim.finetune), for the "
        "twin's -ft methods.",
        params=("seed", "assets.contact_tau", "bench", "model", "pose", "warmup", "sft", "sim.tasks", "sim.finetune"),
        deps=(
            "models/warmup",
            "models/sft",
            "src/assemlm/twin/finetune.py",
            "src/assemlm/assets",
            "src/assemlm/bench",
            "src/assemlm/training",
            "src/assemlm/model",
            "src/assemlm/geometry",
        ),
        outs=("data/finetune", "models/finetune"),
        metrics="metrics/finetune.json",
        persist=True,
        system_metrics=True,
    ),
    Stage(
        name="twin",
        function="assemlm.twin.stage:run_stage",
        description="The four real tasks on a simulated Rizon 4s (DESIGN 9): k/30 per task and method beside the "
        "paper's figures.",
        params=TWIN_SETTINGS,
        deps=(
            "models/warmup",
            "models/sft",
            "models/finetune",
            "src/assemlm/twin",
            "src/assemlm/sim",
            "src/assemlm/geometry",
            "src/assemlm/assets/procedural",
            "src/assemlm/bench",
            "src/assemlm/model",
            "src/assemlm/predict",
        ),
        # finished trials are kept (trials.jsonl) so that a killed run resumes; the stage
        # starts over itself when the settings that decide outcomes change
        outs=("reports/sim", "data/twin", "real_logs/sim"),
        metrics="metrics/twin.json",
        persist=True,
    ),
    Stage(
        name="replay",
        function="assemlm.replay.stage:run_stage",
        description="Robot recordings (real_logs: MCAP, rosbag2, ROS 1) replayed offline into the twin's success "
        "tables, FK checks and re-inference (DESIGN 8).",
        params=("logs",),
        deps=("real_logs", "models/sft", "src/assemlm/replay", "src/assemlm/logs", "src/assemlm/twin"),
        outs=("reports/replay",),
        metrics="metrics/replay.json",
    ),
)

STAGE_BY_NAME: dict[str, Stage] = {s.name: s for s in STAGES}


def load_stage_params(path: Path, profile: str | None = None, overrides: dict[str, Any] | None = None) -> Params:
    """:func:`~assemlm.config.load_params`, then the names the stages look up in their
    registries (procedural categories, source adapters and their options, evaluated
    methods, the warm-up's pose head) checked at once, so that a typo fails before any stage runs, not when the
    stage that reads it is reached."""
    from assemlm.assets.ingest import setting_problems as asset_problems
    from assemlm.eval.methods import setting_problems as method_problems
    from assemlm.model.heads import HEADS

    params = load_params(path, profile=profile, overrides=overrides)
    problems = asset_problems(params.assets) + method_problems(params.eval.methods)
    problems += unknown_names("warmup.head", [params.warmup.head], HEADS, "head")
    if problems:
        raise settings_error(str(path), problems)
    return params


def stage_order() -> list[str]:
    """Stage names in dependency order (each stage's deps come from earlier outs)."""
    produced: dict[str, str] = {out: s.name for s in STAGES for out in s.outs}
    ordered: list[str] = []
    pending = list(STAGES)
    while pending:
        for stage in pending:
            upstream = {
                name
                for d in stage.deps
                for out, name in produced.items()
                if d == out or out.startswith(d.rstrip("/") + "/")
            }  # a dependency on a folder holding another's out
            if upstream <= set(ordered):
                ordered.append(stage.name)
                pending.remove(stage)
                break
        else:
            raise RuntimeError(f"stage registry has a cycle among {[s.name for s in pending]}")
    return ordered


def upstream_of(name: str) -> list[str]:
    """Names of the stages whose outs ``name`` depends on."""
    produced = {out: s.name for s in STAGES for out in s.outs}
    return sorted({produced[d] for d in STAGE_BY_NAME[name].deps if d in produced})


#: ``dvc plots show`` views (top-level ``plots`` of dvc.yaml): each folder's CSVs (one per
#: split and method, see :mod:`assemlm.eval.plots`) as one bar chart with a series per file.
PLOT_DEFINITIONS = [
    {
        f"reports/plots/{metric}": {
            "x": metric,
            "y": "category",
            "template": "bar_horizontal",
            "title": f"{title} per category",
        }
    }
    for metric, title in (("rmse_t", "RMSE(T)"), ("scd", "SCD"))
] + [
    {
        f"reports/verify_plots/{metric}": {
            "x": metric,
            "y": "category",
            "template": "bar_horizontal",
            "title": f"{title} per category (verify)",
        }
    }
    for metric, title in (("sr", "Geometric SR"), ("physics_sr", "Physics SR"))
]


def dvc_yaml_text() -> str:
    """The ``dvc.yaml`` this registry defines."""
    stages: dict[str, Any] = {}
    for name in stage_order():
        s = STAGE_BY_NAME[name]
        entry: dict[str, Any] = {
            "desc": s.description,
            "cmd": f"assemlm {s.name}",
            "params": list(s.params),
            "deps": list(s.deps),
            "outs": [{o: {"persist": True}} for o in s.outs] if s.persist else list(s.outs),
            "metrics": [{s.metrics: {"cache": False, "persist": True}}],
        }
        if s.plots:
            entry["plots"] = [{p: {"cache": False}} for p in s.plots]
        stages[name] = entry
    header = "# Generated from src/assemlm/stages.py by `assemlm dvc-yaml`; do not edit by hand.\n"
    return header + yaml.safe_dump({"stages": stages, "plots": PLOT_DEFINITIONS}, sort_keys=False, width=100)


def is_main_process() -> bool:
    """False in the non-zero ranks of a multi-process launch (``torchrun`` sets ``RANK``)."""
    return os.environ.get("RANK", "0") == "0"


def run_stage(name: str, params: Params, workdir: Path, tracking_root: Path) -> dict[str, Any]:
    """Run one stage as an MLflow run: call it in ``workdir`` (where params.yaml and the outs
    live), write its metrics JSON, log the metrics to the store of ``tracking_root``."""
    import mlflow

    from assemlm import tracking

    stage = STAGE_BY_NAME[name]
    function = stage.load()
    if not is_main_process():
        return function(params, workdir)  # under `accelerate launch`: rank 0 tracks and writes
    with tracking.tracked_run(name, params, tracking_root, system_metrics=stage.system_metrics):
        metrics = function(params, workdir)
        write_json_atomic(workdir / stage.metrics, metrics)
        tracking.log_metrics(metrics)
        mlflow.log_artifact(str(workdir / stage.metrics))
    return metrics
