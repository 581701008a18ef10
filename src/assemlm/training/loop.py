"""Pieces every training loop shares (warm-up and SFT): the train/validation split by
object, the seeded epoch shuffle, the allocator setting, the optimizer and its learning-rate
schedule, resuming from the newest checkpoint of the same run, MLflow metric logging and
whole-directory replacement."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import math
import platform
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Sampler

from assemlm.seeding import stable_fraction
from assemlm.training.checkpoints import TrainerState, list_checkpoints, load_checkpoint, read_trainer_state

logger = logging.getLogger(__name__)


def split_train_val(object_ids: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the training and validation steps: whole objects go to validation when
    their stable hash falls below ``val_fraction``."""
    held_out = np.array([stable_fraction(seed, "warmup-val", o) < val_fraction for o in object_ids], dtype=bool)
    return np.flatnonzero(~held_out), np.flatnonzero(held_out)


class EpochShuffle(Sampler[int]):
    """A permutation of ``range(n)`` drawn from ``(seed, epoch)`` (set with :meth:`set_epoch`)."""

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.seed, self.epoch = n, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        return iter(np.random.default_rng([self.seed, self.epoch]).permutation(self.n).tolist())


#: glibc ``mallopt`` parameters (malloc.h) and the size up to which freed memory is kept.
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
KEPT_BYTES = 1 << 30


def keep_freed_memory() -> bool:
    """Make glibc's malloc serve allocations up to 1 GiB from its heap and keep what is freed
    there, for the rest of the process; whether it applied (False off glibc). By default an
    allocation above 32 MiB is a fresh ``mmap`` returned to the system when freed: a training
    step's gradient of the tiny profile's 151,936 x 64 token embedding (39 MB) was then mapped
    and page-faulted anew every step, a third of a CPU SFT step (two threads, batch 2:
    ``benchmarks/bench_assemlm.py``). Kept, the heap grows over the first few steps (aligned
    blocks leave some freed ones a few bytes short) and then serves the rest; the process keeps
    its peak heap."""
    if platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    return bool(libc.mallopt(M_MMAP_THRESHOLD, KEPT_BYTES) and libc.mallopt(M_TRIM_THRESHOLD, KEPT_BYTES))


def adamw(parameters, lr: float, weight_decay: float = 0.01) -> torch.optim.AdamW:
    """AdamW as one fused kernel over every parameter (CPU and GPU alike; the same update as
    torch's default per-tensor loop up to rounding). On the tiny profile's AssemLM, whose
    151,936 x 64 token embedding is 9.7M of its 10M parameters, the loop took 16% (two
    threads, batch 2: ``benchmarks/bench_assemlm.py``) to 28% (one thread, batch 4) of a CPU
    training step under malloc's default thresholds, 2% with :func:`keep_freed_memory`."""
    return torch.optim.AdamW(parameters, lr=lr, weight_decay=weight_decay, fused=True)


def lr_factor(step: int, total: int, warmup_steps: int) -> float:
    """Linear ramp over ``warmup_steps``, then cosine decay to 0 at ``total``."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = (step - warmup_steps) / max(1, total - warmup_steps)
    return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def log_metrics(metrics: dict[str, float], step: int) -> None:
    import mlflow

    if mlflow.active_run() is not None:
        mlflow.log_metrics(metrics, step=step)


def replace_dir(tmp: Path, final: Path) -> None:
    shutil.rmtree(final, ignore_errors=True)
    tmp.replace(final)


def resume_or_start(accelerator: Any, root: Path, fingerprint: str) -> TrainerState:
    """The state of the newest checkpoint of this run, or a fresh one (removing checkpoints
    of other settings, which DVC's cache still holds)."""
    found = list_checkpoints(root)
    if found:
        latest = found[-1]
        if read_trainer_state(latest).fingerprint == fingerprint:
            state = load_checkpoint(accelerator, latest)
            if accelerator.is_main_process:
                logger.info("resuming from %s (step %d)", latest, state.step)
            return state
        if accelerator.is_main_process:
            logger.info("%s: checkpoints of other settings or data; starting over", root)
            shutil.rmtree(root)
        accelerator.wait_for_everyone()
    return TrainerState(fingerprint=fingerprint)


def run_summary(state: TrainerState, model: Any, n_train: int, n_val: int, processes: int) -> dict[str, Any]:
    """The stage metrics of a finished run: training time (the one recorded with the last
    checkpoint, so a restarted finished run reports the same), steps, sizes, final losses
    and the last validation."""
    tail = state.history[-max(1, len(state.history) // 10) :]
    return {
        "train_time_s": round(state.elapsed_s, 2),
        "steps": state.step,
        "train_samples": n_train,
        "val_samples": n_val,
        "processes": processes,
        "parameters": sum(p.numel() for p in model.parameters()),
        "final_loss": state.history[-1]["loss"],
        "final_loss_tail_mean": float(np.mean([r["loss"] for r in tail])),
        "val": {k: v for k, v in (state.validation[-1] if state.validation else {}).items() if k != "step"},
    }
