"""The ``release`` stage: the trained models of one profile as released models, each with a
model card, so that a release is the output of one ``dvc repro`` / ``dvc exp run``.

For each trained model the evaluation measured (geometry-only: ``models/warmup/model``;
AssemLM: ``models/sft/model``), ``models/release/<method>/`` holds a copy of the
``save_pretrained`` directory, ``release.json`` (the profile and every setting the models depend on, the
data's content hash, the weights' sha256, the training summary, the evaluation's rows for the
model and for identity) and ``README.md``, the model card generated from it (what the model
is, how it was made and how to remake it, its figures beside identity's, intended use and
limits). Under MLflow the release folder is logged with the stage's run, and the card becomes
the description of the AssemLM registry version that holds these weights.
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path
from typing import Any

from assemlm.bench.shards import read_manifest
from assemlm.config import RELEASE_SETTINGS, Params
from assemlm.fileio import file_sha256, write_json_atomic, write_text_atomic

logger = logging.getLogger(__name__)

RELEASE_DIR = "models/release"
#: method -> (the model directory, the stage metrics of its training, what it is).
RELEASED = {
    "geometry-only": (
        "models/warmup/model",
        "metrics/warmup.json",
        "the geometry warm-up model (point encoder + pose head): the geometry-only baseline",
    ),
    "assemlm": (
        "models/sft/model",
        "metrics/sft.json",
        "AssemLM: the Qwen3-VL backbone with the warm-up point encoder, trained by SFT on the 9 pose tokens",
    ),
}
#: Columns of the card's tables: metric key -> title.
CARD_COLUMNS = {
    "rmse_t": "RMSE(T)",
    "scd": "SCD",
    "sr": "SR",
    "geodesic_deg": "rot. err mean",
    "geodesic_deg_median": "rot. err median",
    "symmetric_deg": "sym. rot. err mean",
    "symmetric_deg_median": "sym. rot. err median",
}
CARD_SPLITS = {"test": "test", "test_so3": "test, both clouds rotated uniformly", "zeroshot": "zero-shot (IKEA-Manual)"}


def release_record(method: str, params: Params, workdir: Path, tables: dict[str, Any]) -> dict[str, Any]:
    """``release.json`` of one released model (see the module docstring)."""
    model_dir, metrics_file, what = RELEASED[method]
    manifest = read_manifest(workdir / "data/bench")
    rows = {
        split: {m: by_method[m]["All"] for m in (method, "identity") if m in by_method}
        for split, by_method in tables.items()
        if method in by_method
    }
    return {
        "method": method,
        "what": what,
        "weights_sha256": file_sha256(workdir / model_dir / "model.safetensors"),
        "data_content_hash": manifest.get("content_hash"),
        "data_counts": {split: counts.get("steps") for split, counts in manifest.get("counts", {}).items()},
        "profile": params.profile,
        "training": json.loads((workdir / metrics_file).read_text()),
        "evaluation": rows,
        "params": {k: v for k, v in params.model_dump(mode="json").items() if k in RELEASE_SETTINGS},
    }


def _cell(metric: str, value: float) -> str:
    if metric == "sr":
        return f"{100 * value:.1f}%"
    return f"{value:.1f}" if metric.endswith(("deg", "median")) else f"{value:.4f}"


def model_card(record: dict[str, Any]) -> str:
    """The model card (markdown with a YAML header) of a :func:`release_record`."""
    method, training = record["method"], record["training"]
    profile = record["profile"]
    remake = "`dvc repro`" if profile == "tiny" else f"`dvc exp run $(assemlm params --profile {profile} --dvc-args)`"
    lines = [
        "---",
        "library_name: assemlm",
        f"tags: [assembly, 6d-pose, point-cloud, {method}]",
        "---",
        "",
        f"# {method} ({profile})",
        "",
        f"{record['what'][0].upper()}{record['what'][1:]}.",
        "",
        "## How it was made",
        "",
        f"- Profile: {profile}; every setting the model depends on is in `release.json` (`params`).",
        f"- Remake: {remake} in a clone of the project (add `-S` overrides where `release.json` differs from the "
        "profile); an interrupted run resumes from its checkpoints.",
        f"- Data: AssemBench content hash `{record['data_content_hash']}`, steps per split "
        + ", ".join(f"{s} {n}" for s, n in record["data_counts"].items()),
        f"- Training: {training.get('steps')} optimizer steps on {training.get('train_samples')} steps "
        f"({training.get('val_samples')} held out for validation), {training.get('train_time_s')} s on "
        f"{training.get('processes')} processes; {training.get('parameters')} parameters.",
        f"- Weights: `model.safetensors`, sha256 `{record['weights_sha256']}`.",
        "",
        "## Evaluation",
        "",
        '"All" rows of `reports/eval/tables.json`, canonical units; the symmetric rotation error is taken '
        "against the nearest rotation the moving part's self-symmetries allow.",
        "",
    ]
    for split, rows in record["evaluation"].items():
        lines += [
            f"{CARD_SPLITS.get(split, split)} ({next(iter(rows.values()))['n']} steps):",
            "",
            "| method | " + " | ".join(CARD_COLUMNS.values()) + " |",
            "|" + "---|" * (len(CARD_COLUMNS) + 1),
        ]
        lines += [
            "| " + " | ".join([m] + [_cell(k, row[k]) if k in row else "" for k in CARD_COLUMNS]) + " |"
            for m, row in rows.items()
        ]
        lines.append("")
    lines += [
        "## Overfit ladder",
        "",
        "That the training can memorise: `tests/training/test_overfit.py` (one asymmetric pair under SO(3); "
        "SFT answers, also from the manual alone) and `benchmarks/bench_ladder.py` (one category, the "
        "asymmetric steps, everything).",
        "",
        "## Intended use and limits",
        "",
        "Research on part-assembly pose prediction from point clouds (and, for AssemLM, manual images and an "
        "instruction), in canonical units (longest side of the assembly 1) and the fixed part's input frame. "
        "Trained on "
        "procedural and the listed real parts only; the figures above are the whole evidence of what it does. "
        "Not a controller: a pose drives a robot only after the physical checks (`assemlm verify`).",
    ]
    return "\n".join(lines) + "\n"


def release(params: Params, workdir: Path) -> dict[str, Any]:
    """Write ``models/release/`` (see the module docstring); returns per released model its
    weights' sha256 and test "All" row."""
    tables_file = workdir / "reports/eval/tables.json"
    if not tables_file.is_file():
        raise FileNotFoundError(f"{tables_file}: no evaluation tables (run `assemlm evaluate`)")
    tables = json.loads(tables_file.read_text())
    methods = [m for m in RELEASED if m in params.eval.methods and (workdir / RELEASED[m][0]).is_dir()]
    if not methods:
        raise ValueError(f"nothing to release: eval.methods has none of {list(RELEASED)} with a trained model")
    out = workdir / RELEASE_DIR
    tmp = out.with_name(f".{out.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    summary = {}
    for method in methods:
        record = release_record(method, params, workdir, tables)
        shutil.copytree(workdir / RELEASED[method][0], tmp / method)
        write_json_atomic(tmp / method / "release.json", record)
        write_text_atomic(tmp / method / "README.md", model_card(record))
        summary[method] = {
            "weights_sha256": record["weights_sha256"],
            "profile": record["profile"],
            "test": record["evaluation"].get("test", {}).get(method, {}),
        }
    shutil.rmtree(out, ignore_errors=True)
    tmp.replace(out)
    return summary


def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage ``release``: :func:`release`, logged to MLflow, the AssemLM card on its
    registry version."""
    import mlflow

    summary = release(params, workdir)
    if mlflow.active_run() is not None:
        mlflow.log_artifacts(str(workdir / RELEASE_DIR), artifact_path="release")
        if "assemlm" in summary:
            logger.info(
                "%s",
                describe_version(
                    params.sft.registered_model,
                    summary["assemlm"]["weights_sha256"],
                    (workdir / RELEASE_DIR / "assemlm/README.md").read_text(),
                ),
            )
    return summary


def describe_version(name: str, weights_sha256: str, card: str) -> str:
    """Set ``card`` as the description of the registry version of ``name`` that holds these
    weights (tagged by the SFT stage); returns what happened."""
    from mlflow import MlflowClient

    from assemlm.training.registry import WEIGHTS_TAG

    client = MlflowClient()
    versions = [
        v for v in client.search_model_versions(f"name = '{name}'") if v.tags.get(WEIGHTS_TAG) == weights_sha256
    ]
    if not versions:
        return f"no version of {name!r} holds these weights: no registry description set"
    version = max(versions, key=lambda v: int(v.version))
    client.update_model_version(name, version.version, description=card)
    return f"{name} v{version.version}: model card set as its description"
