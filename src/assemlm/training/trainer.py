"""The training loop every stage shares (warm-up, SFT and their fine-tuned copies), on
``accelerate``: the optimizer and learning-rate schedule, gradient accumulation, resuming
from the newest checkpoint of the same run, validation and checkpoints every so many
optimizer steps (and at the end), the loss history, MLflow metrics and a progress bar.

A stage says what to train in a :class:`TrainingRun` (the model, the data, its loss and
validation, the settings section whose loop fields it reads) and calls :func:`fit`;
what it writes from the trained model stays with the stage.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset

from assemlm.config import TrainingLoopConfig
from assemlm.log import show_progress
from assemlm.training.checkpoints import (
    CHECKPOINTS,
    TrainerState,
    list_checkpoints,
    read_trainer_state,
    save_checkpoint,
)
from assemlm.training.loop import EpochShuffle, adamw, keep_freed_memory, log_metrics, lr_factor, resume_or_start

logger = logging.getLogger(__name__)

#: ``loss(model, batch) -> {"loss": total, **parts}``: the total is minimized, every entry
#: (scalar tensors) is averaged over the processes and kept in the history.
LossFunction = Callable[[torch.nn.Module, Any], dict[str, torch.Tensor]]


def make_accelerator(grad_accum: int = 1, mixed_precision: str = "no"):
    """An ``accelerate.Accelerator``: the GPUs when there are any, else the CPU (without
    ``cpu=True`` accelerate runs K launched CPU processes as K separate runs)."""
    from accelerate import Accelerator

    accelerator = Accelerator(
        cpu=not torch.cuda.is_available(), gradient_accumulation_steps=grad_accum, mixed_precision=mixed_precision
    )
    if accelerator.is_main_process:
        logger.info(
            "training on %d process(es): %s, %s",
            accelerator.num_processes,
            accelerator.distributed_type.value,
            accelerator.device,
        )
    return accelerator


@dataclass
class TrainingRun:
    """What :func:`fit` trains and how.

    ``settings``: the stage's section (``params.warmup``, ``params.sft``): the loop's fields of
    :class:`~assemlm.config.TrainingLoopConfig` with its ``epochs``, ``batch_size``, ``lr`` and
    optionally ``grad_accum``, named ``section`` in messages; ``validate(model)`` runs on the main
    process in eval mode and returns a row of metrics that ``describe`` prints as one line;
    ``fingerprint``: what makes two runs the same run (a checkpoint of another is not
    resumed); ``on_epoch(epoch)``: called before each epoch (e.g. the data's augmentation)."""

    name: str
    section: str
    settings: TrainingLoopConfig
    model: torch.nn.Module
    train_set: Dataset
    loss: LossFunction
    fingerprint: str
    out_dir: Path
    data_label: str
    validate: Callable[[torch.nn.Module], dict[str, float]] | None = None
    describe: Callable[[dict[str, float]], str] = str
    collate_fn: Callable | None = None
    on_epoch: Callable[[int], None] | None = None
    progress: bool = True


def _loader(accelerator, run: TrainingRun, seed: int) -> DataLoader:
    cfg = run.settings
    per_step = cfg.batch_size * accelerator.num_processes
    if len(run.train_set) < per_step:
        raise ValueError(
            f"{run.data_label}: {len(run.train_set)} training steps, fewer than one batch "
            f"({run.section}.batch_size {cfg.batch_size} x {accelerator.num_processes} processes)"
        )
    return DataLoader(
        run.train_set,
        batch_size=cfg.batch_size,
        sampler=EpochShuffle(len(run.train_set), seed),
        drop_last=True,
        num_workers=cfg.num_workers,
        collate_fn=run.collate_fn,
    )


def fit(accelerator, run: TrainingRun, seed: int) -> tuple[TrainerState, torch.nn.Module]:
    """Train (or resume) ``run``: ``(state, the unwrapped trained model)``; the newest
    checkpoints are kept under ``out_dir/checkpoints``."""
    from tqdm.auto import tqdm

    cfg = run.settings
    grad_accum = getattr(cfg, "grad_accum", 1)
    keep_freed_memory()
    optimizer = adamw(run.model.parameters(), cfg.lr, cfg.weight_decay)
    model, optimizer, loader = accelerator.prepare(run.model, optimizer, _loader(accelerator, run, seed))
    total_steps = cfg.epochs * (len(loader) // grad_accum)
    if total_steps < 1:
        raise ValueError(
            f"{run.data_label}: {len(loader)} batches per epoch, fewer than {run.section}.grad_accum = {grad_accum}"
        )
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, total_steps, cfg.warmup_steps))
    accelerator.register_for_checkpointing(scheduler)
    state = resume_or_start(accelerator, run.out_dir / CHECKPOINTS, run.fingerprint)
    unwrapped = accelerator.unwrap_model(model)
    main = accelerator.is_main_process
    bar = tqdm(
        total=total_steps,
        initial=state.step,
        desc=run.name,
        unit="step",
        mininterval=2.0,
        disable=not (run.progress and main and show_progress()),
        file=sys.stderr,
    )
    started = time.perf_counter() - state.elapsed_s
    samples_seen, rate_start = 0, time.perf_counter()

    def checkpoint() -> None:
        state.elapsed_s = time.perf_counter() - started
        save_checkpoint(accelerator, unwrapped, state, run.out_dir / CHECKPOINTS, cfg.keep_checkpoints)

    validated_at = [state.step if state.step else -1]  # the same on every process

    def maybe_validate(force: bool = False) -> None:
        if run.validate is None or validated_at[0] == state.step or not (force or state.step % cfg.val_every == 0):
            return
        validated_at[0] = state.step
        if main:
            unwrapped.eval()
            row = {"step": state.step} | run.validate(unwrapped)
            unwrapped.train()
            state.validation.append(row)
            log_metrics({f"val/{k}": v for k, v in row.items() if k != "step"}, state.step)
            bar.write(f"step {state.step}: {run.describe(row)}")
        accelerator.wait_for_everyone()

    model.train()
    batches_to_skip = state.batch_in_epoch * grad_accum
    for epoch in range(state.epoch, cfg.epochs):
        loader.set_epoch(epoch)
        if run.on_epoch is not None:
            run.on_epoch(epoch)
        batches = accelerator.skip_first_batches(loader, batches_to_skip) if batches_to_skip else loader
        batches_to_skip = 0
        for batch in batches:
            with accelerator.accumulate(model):
                losses = run.loss(model, batch)
                accelerator.backward(losses["loss"])
                if accelerator.sync_gradients and cfg.grad_clip is not None:
                    accelerator.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optimizer.step()
                scheduler.step()
                optimizer.zero_grad(set_to_none=True)
            samples_seen += cfg.batch_size * accelerator.num_processes
            if not accelerator.sync_gradients:
                continue
            state.step += 1
            state.batch_in_epoch += 1
            means = accelerator.reduce(torch.stack([v.detach() for v in losses.values()]), "mean")
            row = {
                "step": state.step,
                **{k: float(v) for k, v in zip(losses, means)},
                "lr": float(scheduler.get_last_lr()[0]),
            }
            state.history.append(row)
            if main and state.step % cfg.log_every == 0:
                rate = samples_seen / max(1e-9, time.perf_counter() - rate_start)
                log_metrics(
                    {f"train/{k}": v for k, v in row.items() if k != "step"} | {"train/samples_per_s": rate}, state.step
                )
            bar.update(1)
            bar.set_postfix(loss=f"{row['loss']:.4f}", refresh=False)
            maybe_validate()
            if state.step % cfg.checkpoint_every == 0:
                checkpoint()
            if state.step >= total_steps:
                break
        state.epoch, state.batch_in_epoch = epoch + 1, 0
    bar.close()
    maybe_validate(force=True)
    found = list_checkpoints(run.out_dir / CHECKPOINTS)
    if not found or read_trainer_state(found[-1]).step != state.step:
        checkpoint()
    return state, unwrapped
