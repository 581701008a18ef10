"""Training checkpoints that survive a kill: one directory per checkpoint,
``<out>/checkpoints/step-00000100/`` holding

- ``model/``: the model as a ``save_pretrained`` directory (loadable on its own);
- ``state/``: ``accelerate`` state (model, optimizer, scheduler, RNG of every process);
- ``trainer_state.json``: :class:`TrainerState` (step, position in the epoch, loss history).

A checkpoint is written under a temporary name and renamed when complete, so the newest
``step-*`` directory is always whole; older ones beyond ``keep`` are removed.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field, ValidationError

CHECKPOINTS = "checkpoints"
STATE_FILE = "trainer_state.json"
_PREFIX = "step-"


class TrainerState(BaseModel):
    """Where training stands; saved with every checkpoint and enough to resume exactly."""

    fingerprint: str = Field(description="Hash of the settings and data the run trains on.")
    step: int = Field(default=0, description="Optimizer steps done.")
    epoch: int = Field(default=0, description="Epoch of the next batch.")
    batch_in_epoch: int = Field(default=0, description="Batches of `epoch` already consumed.")
    elapsed_s: float = Field(default=0.0, description="Training wall time so far (s).")
    history: list[dict[str, float]] = Field(default=[], description="Per step: step, loss, parts, lr.")
    validation: list[dict[str, float]] = Field(default=[], description="Per validation: step and metrics.")


def checkpoint_name(step: int) -> str:
    return f"{_PREFIX}{step:08d}"


def list_checkpoints(root: Path) -> list[Path]:
    """Complete checkpoints under ``root`` (those with a trainer state), oldest first."""
    if not root.is_dir():
        return []
    found = [p for p in root.iterdir() if p.is_dir() and p.name.startswith(_PREFIX) and (p / STATE_FILE).is_file()]
    return sorted(found, key=lambda p: p.name)


def read_trainer_state(checkpoint: Path) -> TrainerState:
    path = checkpoint / STATE_FILE
    try:
        return TrainerState.model_validate(json.loads(path.read_text()))
    except (OSError, json.JSONDecodeError, ValidationError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"{path}: not a trainer state ({exc}); delete {checkpoint} to resume from an earlier checkpoint"
        ) from None


def save_checkpoint(accelerator: Any, model: Any, state: TrainerState, root: Path, keep: int) -> Path:
    """Write checkpoint ``state.step`` under ``root`` (every process must call this: each
    saves its RNG state); ``model`` is the unwrapped model (``save_pretrained``). Returns the
    checkpoint directory. Removes all but the ``keep`` newest."""
    final = root / checkpoint_name(state.step)
    tmp = root / f".{final.name}.tmp"
    if accelerator.is_main_process:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    accelerator.wait_for_everyone()
    accelerator.save_state(str(tmp / "state"), safe_serialization=True)
    if accelerator.is_main_process:
        model.save_pretrained(tmp / "model")
        (tmp / STATE_FILE).write_text(state.model_dump_json(indent=1) + "\n")
        shutil.rmtree(final, ignore_errors=True)
        tmp.replace(final)
        for old in list_checkpoints(root)[:-keep]:
            shutil.rmtree(old)
    accelerator.wait_for_everyone()
    return final


def load_checkpoint(accelerator: Any, checkpoint: Path) -> TrainerState:
    """Restore model, optimizer, scheduler and RNG states from ``checkpoint`` into the
    prepared objects; a broken checkpoint is a ``ValueError`` naming it."""
    state = read_trainer_state(checkpoint)
    try:
        accelerator.load_state(str(checkpoint / "state"))
    except Exception as exc:  # accelerate raises many kinds (OSError, RuntimeError, KeyError, pickle errors)
        raise ValueError(
            f"{checkpoint}: cannot resume from this checkpoint ({type(exc).__name__}: {exc}); "
            "delete it to resume from an earlier one"
        ) from None
    return state
