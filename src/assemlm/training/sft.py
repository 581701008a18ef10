"""Stage 2, supervised fine-tuning (DESIGN 5): ``assemlm sft`` trains the whole AssemLM
(backbone, point encoder from the warm-up stage, projectors) with cross-entropy on the 9
pose tokens only, on the variant ``sft.manual_style`` x ``sft.instruction`` (the paper's
standard one: Freestyle manuals, vague instructions). ``assemlm sft_ablations`` trains each
model of ``sft.ablations`` (the paper's: no manual, no instruction, no DeepStack, the
non-equivariant encoder, no warm-up) the same way.

Outputs (``models/sft/``, ``models/sft_ablations/<ablation>/``):

- ``model/``: the final model with its tokenizer and image-processor settings
  (:func:`assemlm.model.factory.save_assemlm`; ``assemlm predict`` and the evaluation load it);
- ``history.json``: the loss per optimizer step and every validation;
- ``checkpoints/step-NNNNNNNN/``: resume points (:mod:`.checkpoints`).

Runs through ``accelerate`` (``sft.bf16``: bf16 mixed precision; ``sft.grad_accum``:
gradient accumulation; multi-GPU with ``accelerate launch``); ``sft.gradient_checkpointing``
turns on activation checkpointing in the backbone. Validation decodes ``sft.val_samples``
held-out train steps (``model.decoding``) and reports the DESIGN 6 metrics. The main
model is registered in the MLflow model registry with the alias ``candidate``
(:mod:`assemlm.training.registry`).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Subset

from assemlm.bench.generate import BENCH_DIR
from assemlm.bench.loaders import BenchDataset, BenchSample, required_split_shards, variant_from_params
from assemlm.bench.shards import read_manifest, read_split
from assemlm.config import SFT_SETTINGS, Params, params_hash
from assemlm.fileio import file_sha256
from assemlm.geometry.pose import rotations_from_pose9
from assemlm.geometry.symmetry import rotation_classes
from assemlm.model.decoding import predict_samples
from assemlm.model.factory import build_assemlm, load_assemlm, save_assemlm
from assemlm.model.pretrained import WEIGHTS_FILE
from assemlm.model.processor import AssemLMProcessor, PoseSample
from assemlm.seeding import stable_seed
from assemlm.steps import StepBatch, mean_metrics, sample_metrics
from assemlm.training.checkpoints import TrainerState
from assemlm.training.loop import replace_dir, run_summary, split_train_val
from assemlm.training.trainer import TrainingRun, fit, make_accelerator

OUT_DIR = "models/sft"
MODEL_DIR, HISTORY_FILE = "model", "history.json"
#: The warm-up output each encoder kind starts from.
WARMUP_ENCODERS = {"vn_dgcnn": "models/warmup/encoder", "dgcnn": "models/warmup_dgcnn/encoder"}
#: ``params.model`` changes of each ablation (DESIGN 5; ``config.SFT_ABLATIONS``).
ABLATION_SWITCHES: dict[str, dict[str, Any]] = {
    "no_manual": {"use_manual": False},
    "no_instruction": {"use_instruction": False},
    "no_deepstack": {"use_deepstack": False},
    "dgcnn": {"encoder": "dgcnn"},
    "no_warmup": {"use_warmup": False},
}


def ablation_params(params: Params, ablation: str | None) -> Params:
    """``params`` with the ``model`` switches of ``ablation`` (``None``: unchanged)."""
    if ablation is None:
        return params
    if ablation not in ABLATION_SWITCHES:
        raise ValueError(f"unknown SFT ablation {ablation!r}; known: {list(ABLATION_SWITCHES)}")
    model = params.model.model_copy(update=ABLATION_SWITCHES[ablation])
    return params.model_copy(update={"model": model})


ABLATIONS_DIR = "models/sft_ablations"


def out_dir_name(ablation: str | None) -> str:
    """Where the main model (``None``) or an ablation's model is trained."""
    return OUT_DIR if ablation is None else f"{ABLATIONS_DIR}/{ablation}"


# ----------------------------------------------------------------------------- data
def to_pose_sample(item: BenchSample, with_label: bool = True) -> PoseSample:
    return PoseSample(
        item["fixed_cloud"],
        item["moving_cloud"],
        item.get("manual_before"),
        item.get("manual_after"),
        item.get("instruction", ""),
        item["pose_bins"] if with_label else None,
    )


class SFTCollator:
    """Bench items -> a training batch through the processor (labels on the pose tokens)."""

    def __init__(self, processor: AssemLMProcessor) -> None:
        self.processor = processor

    def __call__(self, items: list[BenchSample]) -> dict[str, torch.Tensor]:
        return self.processor([to_pose_sample(item) for item in items], train=True)


def train_val_split(params: Params, bench_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """Indices into the train split (shard order) of the SFT and validation steps: whole
    objects held out by the same stable hash as the warm-up's."""
    object_ids = np.asarray(read_split(bench_dir, "train", ["object_id"]).column("object_id").to_pylist())
    return split_train_val(object_ids, params.sft.val_fraction, params.seed)


def validation_set(items: list[BenchSample]) -> tuple[list[PoseSample], StepBatch | None]:
    """The validation steps as prompts (no labels) and as a :class:`StepBatch` for the
    metrics, built once per run (``[], None`` without validation steps)."""
    if not items:
        return [], None
    stacked = [
        np.stack([np.asarray(item[key], dtype=np.float64) for item in items])
        for key in ("fixed_cloud", "moving_cloud", "label_R", "label_t")
    ]
    return [to_pose_sample(item, with_label=False) for item in items], StepBatch(*stacked)


def validate(
    model: Any,
    processor: AssemLMProcessor,
    samples: list[PoseSample],
    batch: StepBatch,
    params: Params,
    classes: np.ndarray | None = None,
) -> dict[str, float]:
    """Mean DESIGN 6 metrics of decoding ``samples`` (``model.decoding``) against ``batch``'s
    labels, with the parse-failure share (and with the labels' rotation ``classes`` the
    symmetric rotation error)."""
    pose9, parsed, _ = predict_samples(
        model,
        processor,
        samples,
        params.model.decoding,
        params.model.expected_value_decoding,
        params.pose.translation_range,
    )
    R_hat, t_hat = rotations_from_pose9(pose9)
    values = sample_metrics(batch, R_hat, t_hat, params.eval.success_threshold, classes)
    return mean_metrics(values) | {"parse_failure": float(1 - parsed.mean())}


def run_fingerprint(
    params: Params, bench_dir: Path, encoder_dir: Path | None, num_processes: int, init_from: Path | None = None
) -> str:
    """What makes two runs the same run: the settings, the data, the starting encoder or model,
    the layout."""
    manifest = read_manifest(bench_dir)
    encoder = None if encoder_dir is None else [file_sha256(p) for p in sorted(encoder_dir.rglob("*")) if p.is_file()]
    start = None if init_from is None else file_sha256(init_from / WEIGHTS_FILE)
    return str(
        stable_seed(
            params_hash(params, SFT_SETTINGS),
            manifest.get("content_hash"),
            encoder,
            num_processes,
            *([start] if start else []),
        )
    )


def warmup_encoder_dir(params: Params, workdir: Path) -> Path | None:
    """The warm-up encoder SFT starts from (``None`` with ``model.use_warmup`` off); a
    missing one names the stage to run."""
    if not params.model.use_warmup:
        return None
    directory = workdir / WARMUP_ENCODERS[params.model.encoder]
    if not directory.is_dir():
        stage = Path(WARMUP_ENCODERS[params.model.encoder]).parent.name
        raise FileNotFoundError(
            f"{directory}: no warm-up encoder (run `assemlm {stage}`, or set model.use_warmup false)"
        )
    return directory


# ----------------------------------------------------------------------------- training
def train_sft(
    params: Params,
    workdir: Path,
    out_dir: Path,
    progress: bool = True,
    init_from: Path | None = None,
    bench_dir: Path | None = None,
) -> dict[str, Any]:
    """Train (or resume) one SFT model on ``bench_dir`` (default ``<workdir>/data/bench``), from
    the warm-up encoder or from the whole model saved in ``init_from`` (fine-tuning; same model
    settings); writes ``out_dir`` and returns the stage metrics."""
    from accelerate.utils import set_seed

    cfg = params.sft
    bench_dir = bench_dir or workdir / BENCH_DIR
    if not (bench_dir / "manifest.json").is_file():
        raise FileNotFoundError(f"{bench_dir}: no AssemBench manifest (run `assemlm generate`)")
    required_split_shards(bench_dir, "train")
    accelerator = make_accelerator(cfg.grad_accum, "bf16" if cfg.bf16 else "no")
    set_seed(params.seed)
    encoder_dir = warmup_encoder_dir(params, workdir) if init_from is None else None
    model, processor = build_assemlm(params, encoder_dir)
    if init_from is not None:
        model.load_state_dict(load_assemlm(init_from)[0].state_dict())
    if cfg.gradient_checkpointing:
        model.vlm.gradient_checkpointing_enable()
    data = BenchDataset(bench_dir, "train", variant_from_params(params), with_images=params.model.use_manual)
    train_index, val_index = train_val_split(params, bench_dir)
    train_set = Subset(data, train_index.tolist())
    val_samples, val_batch = validation_set([data[int(i)] for i in val_index[: cfg.val_samples]])
    val_classes = rotation_classes(val_batch.moving_cloud) if val_samples else None

    run = TrainingRun(
        name="sft",
        section="sft",
        settings=cfg,
        model=model,
        train_set=train_set,
        loss=lambda m, batch: {"loss": m(**batch).loss},
        fingerprint=run_fingerprint(params, bench_dir, encoder_dir, accelerator.num_processes, init_from),
        out_dir=out_dir,
        data_label=str(bench_dir),
        validate=(lambda m: validate(m, processor, val_samples, val_batch, params, val_classes))
        if val_samples
        else None,
        describe=lambda row: (
            f"validation RMSE(T) {row['rmse_t']:.4f}, SCD {row['scd']:.4f}, SR {100 * row['sr']:.1f}%, "
            f"symmetric rotation error {row['symmetric_deg']:.1f} deg, parse failures {100 * row['parse_failure']:.1f}%"
        ),
        collate_fn=SFTCollator(processor),
        progress=progress,
    )
    state, model = fit(accelerator, run, params.seed)
    metrics = run_summary(state, model, len(train_set), len(val_samples), accelerator.num_processes)
    if accelerator.is_main_process:
        _write_outputs(model, processor, state, metrics, out_dir)
    accelerator.wait_for_everyone()
    return metrics


def _write_outputs(
    model: Any, processor: AssemLMProcessor, state: TrainerState, metrics: dict[str, Any], out_dir: Path
) -> None:
    from assemlm.fileio import write_json_atomic

    tmp = out_dir / f".{MODEL_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    save_assemlm(model, processor, tmp)
    replace_dir(tmp, out_dir / MODEL_DIR)
    write_json_atomic(
        out_dir / HISTORY_FILE, {"history": state.history, "validation": state.validation, "metrics": metrics}
    )


# ----------------------------------------------------------------------------- stage entries
def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage ``sft``: the main model; registered as the MLflow ``candidate``."""
    from assemlm.training.registry import register_candidate

    out_dir = workdir / OUT_DIR
    metrics = train_sft(params, workdir, out_dir)
    version = register_candidate(out_dir / MODEL_DIR, params.sft.registered_model)
    if version is not None:
        metrics["registered_version"] = version
    return metrics


def run_ablations_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage ``sft_ablations``: one model per ``sft.ablations`` entry (none: nothing)."""
    (workdir / ABLATIONS_DIR).mkdir(parents=True, exist_ok=True)
    return {
        name: train_sft(ablation_params(params, name), workdir, workdir / out_dir_name(name))
        for name in params.sft.ablations
    }
