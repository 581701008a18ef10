"""The geometry warm-up stages (DESIGN 5, stage 1): ``assemlm warmup`` trains the point
encoder of ``params.model.encoder`` with the pose head of ``params.warmup.head`` on the
train split's clouds and labels; ``assemlm warmup_dgcnn`` trains the plain DGCNN encoder
behind the same head (the "w/o equivariant" ablation).

Outputs (``models/warmup/`` and ``models/warmup_dgcnn/``):

- ``model/``: the whole pose model, ``save_pretrained`` (the geometry-only baseline);
- ``encoder/``: the encoder alone, ``save_pretrained`` (what SFT loads);
- ``history.json``: the loss per optimizer step and every validation;
- ``checkpoints/step-NNNNNNNN/``: the newest checkpoints (:mod:`.checkpoints`), from which a
  killed run resumes: the same settings and data continue where they stopped and give the
  same loss curve; other settings start over.

Runs through ``accelerate``: one process here, ``accelerate launch --multi_gpu
--num_processes K -m assemlm.cli warmup`` for K processes (GPUs, or CPU processes over gloo
on a machine without GPUs). The batch size is per process. Validation (DESIGN 6 metrics on
train objects held out by a stable hash, ``warmup.val_fraction``) runs on the main process.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from assemlm.bench.generate import BENCH_DIR
from assemlm.bench.loaders import required_split_shards
from assemlm.bench.shards import read_manifest, read_pose_arrays
from assemlm.config import WARMUP_SETTINGS, Params, WarmupConfig, params_hash
from assemlm.fileio import file_sha256, write_json_atomic
from assemlm.geometry.losses import assembled_moving, contact_loss, contact_targets, pose_loss
from assemlm.geometry.perturb import rotate_inputs
from assemlm.geometry.pose import pose9_from_rt
from assemlm.geometry.rotations import axis_angle_to_matrix, random_rotations
from assemlm.geometry.symmetry import pad_classes, rotate_classes, self_symmetries
from assemlm.log import show_progress
from assemlm.model.encoders import save_encoder
from assemlm.model.pretrained import WEIGHTS_FILE
from assemlm.model.warmup import WarmupPoseConfig, WarmupPoseModel
from assemlm.seeding import stable_seed
from assemlm.steps import StepBatch, mean_metrics, sample_metrics
from assemlm.training.checkpoints import TrainerState
from assemlm.training.loop import replace_dir, run_summary, split_train_val
from assemlm.training.trainer import TrainingRun, fit, make_accelerator

OUT_DIR = "models/warmup"
DGCNN_OUT_DIR = "models/warmup_dgcnn"
MODEL_DIR, ENCODER_DIR, HISTORY_FILE = "model", "encoder", "history.json"


# ----------------------------------------------------------------------------- data
@dataclass(frozen=True)
class PosePairs:
    """One split's steps as arrays: clouds ``(B, N, 3)`` float32, labels float64."""

    object_ids: np.ndarray  # (B,) str
    fixed: np.ndarray
    moving: np.ndarray
    R: np.ndarray  # (B, 3, 3)
    t: np.ndarray  # (B, 3)

    @classmethod
    def read(cls, bench_dir: Path, split: str) -> PosePairs:
        required_split_shards(bench_dir, split)
        a = read_pose_arrays(bench_dir, split, ("object_id",))
        return cls(a["object_id"], a["fixed_cloud"], a["moving_cloud"], a["label_R"], a["label_t"])

    def subset(self, index: np.ndarray) -> PosePairs:
        return PosePairs(self.object_ids[index], self.fixed[index], self.moving[index], self.R[index], self.t[index])

    def step_batch(self) -> StepBatch:
        return StepBatch(self.fixed.astype(np.float64), self.moving.astype(np.float64), self.R, self.t)


def augmentation_rotations(augment: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(A, B)`` for the fixed and moving clouds: ``so3``: independent uniform;
    ``yaw``: one rotation about z for both (keeps "up", for the ``local`` policy); ``none``."""
    if augment == "so3":
        A, B = random_rotations(rng, 2)
        return A, B
    if augment == "yaw":
        A = axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), rng.uniform(0, 2 * np.pi))
        return A, A
    return np.eye(3), np.eye(3)


def moving_classes(pairs: PosePairs, progress: bool = True) -> np.ndarray:
    """``(B, S, 3, 3)`` float32: the rotation class of every step's moving cloud
    (:func:`~assemlm.geometry.symmetry.rotation_classes`), for the symmetric rotation loss and
    metric; about 30 ms per step of 256 points."""
    from tqdm.auto import tqdm

    clouds = tqdm(
        np.asarray(pairs.moving, dtype=np.float64),
        desc="moving-part symmetries",
        unit="step",
        disable=not (progress and show_progress()),
        mininterval=2.0,
    )
    return pad_classes([self_symmetries(x) for x in clouds]).astype(np.float32)


class PoseDataset(Dataset):
    """Training items ``{"fixed", "moving", "pose9"}`` (float32) with the augmentation of
    ``(seed, epoch, index)``: the same item in the same epoch is the same tensor on every
    run, resumed or not. With ``classes`` (:func:`moving_classes`) each item also has
    ``"classes"``, its moving part's symmetries in the rotated input frame (``B Q B^T``)."""

    def __init__(self, pairs: PosePairs, augment: str, seed: int, classes: np.ndarray | None = None) -> None:
        self.pairs, self.augment, self.seed, self.classes, self.epoch = pairs, augment, seed, classes, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.pairs.t)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        p = self.pairs
        rng = np.random.default_rng([self.seed, self.epoch, i])
        A, B = augmentation_rotations(self.augment, rng)
        X_f, X_m, R, t = p.fixed[i], p.moving[i], p.R[i], p.t[i]
        X_f, X_m, R, t = rotate_inputs(X_f, X_m, R, t, A, B)
        item = {
            "fixed": torch.from_numpy(X_f.astype(np.float32)),
            "moving": torch.from_numpy(X_m.astype(np.float32)),
            "pose9": torch.from_numpy(pose9_from_rt(R, t).astype(np.float32)),
        }
        if self.classes is not None:
            item["classes"] = torch.from_numpy(rotate_classes(self.classes[i], B).astype(np.float32))
        return item


# ----------------------------------------------------------------------------- loop helpers
@dataclass(frozen=True)
class WarmupLoss:
    """One batch's loss: ``total`` = the pose loss's total + ``contact_loss_weight * contact``
    (scalars; ``contact`` is 0 without the contact loss)."""

    total: torch.Tensor
    translation: torch.Tensor
    rotation: torch.Tensor
    contact: torch.Tensor


def training_loss(model: torch.nn.Module, batch: dict[str, torch.Tensor], cfg: WarmupConfig) -> WarmupLoss:
    """The warm-up loss of ``model`` on one batch of :class:`PoseDataset` items: the pose loss
    (``warmup.translation_loss``, weights) and, with ``warmup.contact_loss_weight``, the
    contact loss of both clouds' points against their closeness to the other part in the
    labelled assembled pose (fixed frame)."""
    fixed, moving, label9 = batch["fixed"], batch["moving"], batch["pose9"]
    with_contact = cfg.contact_loss_weight > 0
    out = model(fixed, moving, return_contacts=with_contact)
    pred9 = out[0] if with_contact else out
    classes = batch.get("classes") if cfg.rotation_loss == "symmetric" else None
    if cfg.rotation_loss == "symmetric" and classes is None:
        raise ValueError("warmup.rotation_loss: symmetric needs batches with rotation classes (PoseDataset classes=)")
    pose = pose_loss(
        pred9,
        label9,
        cfg.translation_loss_weight,
        cfg.rotation_loss_weight,
        translation=cfg.translation_loss,
        classes=classes,
        moving_centroid=moving.mean(dim=1),
    )
    if not with_contact:
        return WarmupLoss(pose.total, pose.translation, pose.rotation, torch.zeros_like(pose.total))
    _, logits_f, logits_m = out
    with torch.no_grad():
        placed = assembled_moving(moving, label9)
        target_f = contact_targets(fixed, placed, cfg.contact_radius)
        target_m = contact_targets(placed, fixed, cfg.contact_radius)
    contact = (contact_loss(logits_f, target_f) + contact_loss(logits_m, target_m)) / 2
    return WarmupLoss(pose.total + cfg.contact_loss_weight * contact, pose.translation, pose.rotation, contact)


def validate(model: WarmupPoseModel, batch: StepBatch, threshold: float, classes: np.ndarray) -> dict[str, float]:
    """Mean DESIGN 6 metrics of ``model`` on the validation steps (SR as a share) and the
    symmetric rotation error against their rotation ``classes (B, S, 3, 3)``."""
    R_hat, t_hat = model.predict(batch.fixed_cloud, batch.moving_cloud)
    return mean_metrics(sample_metrics(batch, R_hat, t_hat, threshold, classes.astype(np.float64)))


def run_fingerprint(
    params: Params, bench_dir: Path, encoder_kind: str, num_processes: int, init_from: Path | None = None
) -> str:
    """What makes two runs the same run: the stage's settings, the data, the starting weights
    and the layout."""
    manifest = read_manifest(bench_dir)
    settings = params_hash(params, WARMUP_SETTINGS)  # model.encoder: encoder_kind
    start = None if init_from is None else file_sha256(init_from / WEIGHTS_FILE)
    return str(stable_seed(settings, manifest.get("content_hash"), encoder_kind, num_processes, start))


# ----------------------------------------------------------------------------- training
def initial_model(config: WarmupPoseConfig, init_from: Path | None) -> WarmupPoseModel:
    """A random model of ``config``, or the weights of the warm-up model saved in
    ``init_from`` (its config must equal ``config``; a clear ``ValueError`` names the
    directory and the settings that differ)."""
    if init_from is None:
        return WarmupPoseModel(config)
    start = WarmupPoseModel.from_pretrained(init_from)
    if start.config != config:
        ours, theirs = config.model_dump(), start.config.model_dump()
        differ = sorted(k for k in ours if ours[k] != theirs.get(k))
        raise ValueError(
            f"{init_from}: warmup.init_from has other model settings than this run ({', '.join(differ)}: "
            f"{[theirs.get(k) for k in differ]} there, {[ours[k] for k in differ]} here)"
        )
    return start


def train_warmup(
    params: Params,
    bench_dir: Path,
    out_dir: Path,
    encoder_kind: str | None = None,
    progress: bool = True,
    init_from: Path | None = None,
) -> dict[str, Any]:
    """Train (or resume) one warm-up model, from random weights or those saved in
    ``init_from`` (the ``warmup`` stage passes ``params.warmup.init_from`` resolved against
    its workspace; this function does not read that setting itself); writes ``out_dir`` (see the module docstring) and returns the stage metrics
    (training time, steps, final losses, last validation)."""
    from accelerate.utils import set_seed

    cfg = params.warmup
    if not (bench_dir / "manifest.json").is_file():
        raise FileNotFoundError(f"{bench_dir}: no AssemBench manifest (run `assemlm generate`)")
    accelerator = make_accelerator()
    set_seed(params.seed)
    model_config = WarmupPoseConfig.from_params(params, encoder_kind)
    pairs = PosePairs.read(bench_dir, "train")
    train_index, val_index = split_train_val(pairs.object_ids, cfg.val_fraction, params.seed)
    symmetric = cfg.rotation_loss == "symmetric"
    train_pairs, val_pairs = pairs.subset(train_index), pairs.subset(val_index)
    show = progress and accelerator.is_main_process
    train_classes = moving_classes(train_pairs, show) if symmetric else None
    train_set = PoseDataset(train_pairs, cfg.augment, params.seed, train_classes)
    val, val_classes = val_pairs.step_batch(), moving_classes(val_pairs, show)

    def loss(model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        parts = training_loss(model, batch, cfg)
        return {"loss": parts.total, "loss_t": parts.translation, "loss_r": parts.rotation, "loss_c": parts.contact}

    run = TrainingRun(
        name=f"warmup {model_config.encoder.kind}",
        section="warmup",
        settings=cfg,
        model=initial_model(model_config, init_from),
        train_set=train_set,
        loss=loss,
        fingerprint=run_fingerprint(params, bench_dir, model_config.encoder.kind, accelerator.num_processes, init_from),
        out_dir=out_dir,
        data_label=str(bench_dir),
        validate=(lambda m: validate(m, val, params.eval.success_threshold, val_classes)) if len(val.label_t) else None,
        describe=lambda row: (
            f"validation RMSE(T) {row['rmse_t']:.4f}, SCD {row['scd']:.4f}, SR {100 * row['sr']:.1f}%, "
            f"rotation error {row['geodesic_deg']:.1f} deg (symmetric {row['symmetric_deg']:.1f})"
        ),
        on_epoch=train_set.set_epoch,
        progress=progress,
    )
    state, model = fit(accelerator, run, params.seed)
    # train_time_s is the time recorded with the last checkpoint: a finished run that is
    # started again reports the same figure.
    metrics = run_summary(state, model, len(train_set), len(val.label_t), accelerator.num_processes)
    if accelerator.is_main_process:
        _write_outputs(model, state, metrics, out_dir)
    accelerator.wait_for_everyone()
    return metrics


def _write_outputs(model: WarmupPoseModel, state: TrainerState, metrics: dict[str, Any], out_dir: Path) -> None:
    """The model, the encoder and the history, each replaced whole."""
    import mlflow

    for name, save in ((MODEL_DIR, model.save_pretrained), (ENCODER_DIR, lambda d: save_encoder(model.encoder, d))):
        tmp = out_dir / f".{name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        save(tmp)
        replace_dir(tmp, out_dir / name)
    write_json_atomic(
        out_dir / HISTORY_FILE, {"history": state.history, "validation": state.validation, "metrics": metrics}
    )
    if mlflow.active_run() is not None:
        mlflow.log_artifacts(str(out_dir / MODEL_DIR), artifact_path="warmup_model")
        mlflow.log_artifact(str(out_dir / HISTORY_FILE))


# ----------------------------------------------------------------------------- stage entries
def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage ``warmup``: the encoder of ``params.model.encoder``, started from
    ``params.warmup.init_from`` (relative to ``workdir``) when set."""
    init_from = None if params.warmup.init_from is None else workdir / params.warmup.init_from
    return train_warmup(params, workdir / BENCH_DIR, workdir / OUT_DIR, init_from=init_from)


def run_dgcnn_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage ``warmup_dgcnn``: the non-equivariant DGCNN encoder (the ablation), always
    from random weights (``warmup.init_from`` names a model of the main encoder)."""
    return train_warmup(params, workdir / BENCH_DIR, workdir / DGCNN_OUT_DIR, encoder_kind="dgcnn")
