"""The ``save_pretrained`` / ``from_pretrained`` file contract shared by our models (as in
transformers): a directory with ``config.json`` (a pydantic config) and ``model.safetensors``
(the state dict). One place reads and writes it, with clear errors naming the bad file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TypeVar

import torch
from pydantic import BaseModel, ValidationError
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"

ConfigT = TypeVar("ConfigT", bound=BaseModel)


def save_pretrained(
    module: nn.Module, config: BaseModel, directory: str | Path, weights_dtype: torch.dtype | None = None
) -> Path:
    """Write ``config.json`` and ``model.safetensors`` into ``directory`` (created). The
    weights are written to a temporary name first, so a kill never leaves a torn file.
    ``weights_dtype`` (e.g. ``torch.float16``: half the file of float32) stores the floating
    tensors in that dtype; :func:`load_weights` casts them back to the module's dtype."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tmp = directory / f".{WEIGHTS_FILE}.tmp"
    save_file({k: _stored(v, weights_dtype) for k, v in module.state_dict().items()}, str(tmp))
    tmp.replace(directory / WEIGHTS_FILE)
    tmp = directory / f".{CONFIG_FILE}.tmp"
    tmp.write_text(json.dumps(config.model_dump(mode="json"), indent=2) + "\n")
    tmp.replace(directory / CONFIG_FILE)
    return directory


def _stored(tensor: torch.Tensor, weights_dtype: torch.dtype | None) -> torch.Tensor:
    tensor = tensor.detach().contiguous().cpu()
    return tensor.to(weights_dtype) if weights_dtype is not None and tensor.is_floating_point() else tensor


def load_config(config_class: type[ConfigT], directory: str | Path, what: str) -> ConfigT:
    """``config.json`` of a :func:`save_pretrained` directory as ``config_class``; a missing
    directory, file or invalid config is a ``ValueError`` naming the path."""
    directory = Path(directory)
    for path in (directory / CONFIG_FILE, directory / WEIGHTS_FILE):
        if not path.is_file():
            raise ValueError(f"{path}: missing (not a {what} directory)")
    path = directory / CONFIG_FILE
    try:
        return config_class.model_validate(json.loads(path.read_text()))
    except (json.JSONDecodeError, ValidationError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a {what} config: {exc}") from None


def load_weights(module: nn.Module, directory: str | Path, map_location: str | torch.device = "cpu") -> nn.Module:
    """Load ``model.safetensors`` of ``directory`` into ``module`` (strict; tensors stored in
    another floating dtype are cast to the module's); a truncated, corrupt or mismatched
    file is a ``ValueError`` naming it."""
    path = Path(directory) / WEIGHTS_FILE
    try:
        module.load_state_dict(load_file(str(path), device=str(map_location)))
    except (RuntimeError, OSError, SafetensorError) as exc:
        raise ValueError(f"{path}: cannot load the weights: {exc}") from None
    return module
