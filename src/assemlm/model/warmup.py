"""The geometry warm-up model (DESIGN 5, stage 1): the point encoder and a head that regresses
the 9D pose of the moving part in the fixed input frame, from ``C = G_fixed @ F_moving`` and
``F_fixed``. Also the geometry-only baseline (SE(3)-Assembly / TwoByTwo family).

Translation. The encoder centres each cloud, so the head predicts ``v``, the offset of the
assembled moving part's centroid from the fixed cloud's centroid (fixed frame), and the
model returns ``t = c_f + v - R c_m`` (``c_f``, ``c_m``: the input clouds' centroids), which
places ``X_m @ R.T + t`` with its centroid at ``c_f + v``.

Heads (``WarmupConfig.head``):

- ``mlp``: a plain MLP on the flattened ``[C, F_fixed]`` -> ``v`` and the two rotation
  columns (Gram-Schmidt). Not equivariant.
- ``kabsch`` (the equivariant read-out DESIGN 5 suggests): VN linear maps turn ``C``
  (moving frame) and ``F_fixed`` (fixed frame) into ``K`` matched 3-vectors each; ``R`` is
  their least-squares alignment (SVD, determinant fixed to +1), and ``v`` a VN linear map of
  ``[F_fixed, C @ R.T]`` (both in the fixed frame). Rotating or moving either input cloud
  transforms the predicted pose exactly as it transforms the label.

``save_pretrained(dir)`` / ``from_pretrained(dir)`` follow the transformers contract:
``config.json`` + ``model.safetensors``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import torch
from pydantic import BaseModel, ConfigDict, Field
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from assemlm.geometry.pose import pose9_from_rt
from assemlm.geometry.rotations import gram_schmidt
from assemlm.model.encoders import EncoderConfig, build_encoder, correlation

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"


class WarmupConfig(BaseModel):
    """The warm-up model: its encoder and its pose head."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    encoder: EncoderConfig = EncoderConfig()
    head: Literal["kabsch", "mlp"] = "kabsch"
    vectors: int = Field(default=16, ge=3, le=1024, description="K matched vectors (kabsch head).")
    hidden: int = Field(default=256, ge=8, le=16384, description="MLP head hidden width.")

    @classmethod
    def from_params(cls, params: Any, **overrides: Any) -> WarmupConfig:
        return cls(encoder=EncoderConfig.from_params(params), **overrides)


def kabsch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The rotation ``R (B, 3, 3)`` minimising ``sum_k |R a_k - b_k|^2`` for matched vectors
    ``a``, ``b`` ``(B, K, 3)`` (SVD of the cross-covariance, determinant fixed to +1)."""
    H = b.transpose(1, 2) @ a  # (B, 3, 3) = sum_k b_k a_k^T
    U, _, Vh = torch.linalg.svd(H)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    return U @ D @ Vh


class _VectorMap(nn.Module):
    """A VN linear map of (B, C_in, 3) vectors to (B, C_out, 3): channel mixing only."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(c_out, c_in) / c_in**0.5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.matmul(self.weight, x)


class WarmupPoseModel(nn.Module):
    """``forward(fixed (B, N, 3), moving (B, M, 3)) -> pose9 (B, 9)`` in the fixed input frame."""

    def __init__(self, config: WarmupConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = build_encoder(config.encoder)
        f = config.encoder.width
        if config.head == "kabsch":
            self.moving_vectors = _VectorMap(f, config.vectors)
            self.fixed_vectors = _VectorMap(f, config.vectors)
            self.offset = _VectorMap(2 * f, 1)
        else:
            self.mlp = nn.Sequential(
                nn.Linear(2 * f * 3, config.hidden), nn.LeakyReLU(0.2),
                nn.Linear(config.hidden, config.hidden), nn.LeakyReLU(0.2),
                nn.Linear(config.hidden, 9),
            )

    def forward(self, fixed: torch.Tensor, moving: torch.Tensor) -> torch.Tensor:
        c_f, c_m = fixed.mean(dim=1), moving.mean(dim=1)
        F_f, G_f = self.encoder(fixed)
        F_m, _ = self.encoder(moving)
        C = correlation(G_f, F_m)
        if self.config.head == "kabsch":
            R = kabsch(self.moving_vectors(C), self.fixed_vectors(F_f))
            v = self.offset(torch.cat([F_f, C @ R.transpose(1, 2)], dim=1))[:, 0]
        else:
            raw = self.mlp(torch.cat([C, F_f], dim=1).flatten(1))
            v, R = raw[:, :3], gram_schmidt(raw[:, 3:6], raw[:, 6:9])
        t = c_f + v - (R @ c_m[:, :, None])[:, :, 0]
        return pose9_from_rt(R, t)

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write ``config.json`` and ``model.safetensors`` into ``directory`` (created)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        (directory / CONFIG_FILE).write_text(json.dumps(self.config.model_dump(mode="json"), indent=2) + "\n")
        save_file({k: v.detach().contiguous() for k, v in self.state_dict().items()}, str(directory / WEIGHTS_FILE))
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | Path, map_location: str = "cpu") -> WarmupPoseModel:
        """Load a :meth:`save_pretrained` directory; a missing or mismatched file is a clear
        ``ValueError`` naming it."""
        directory = Path(directory)
        config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
        for path in (config_path, weights_path):
            if not path.is_file():
                raise ValueError(f"{path}: missing (not a warm-up checkpoint directory)")
        try:
            config = WarmupConfig.model_validate(json.loads(config_path.read_text()))
        except (json.JSONDecodeError, ValueError) as exc:
            raise ValueError(f"{config_path}: not a warm-up model config: {exc}") from None
        model = cls(config)
        try:
            state = load_file(str(weights_path), device=map_location)
            model.load_state_dict(state)
        except (RuntimeError, OSError, SafetensorError) as exc:
            raise ValueError(f"{weights_path}: cannot load the weights: {exc}") from None
        return model
