"""The geometry warm-up model (DESIGN 5, stage 1): the point encoder and a head that regresses
the 9D pose of the moving part in the fixed input frame, from ``C = G_fixed @ F_moving`` and
``F_fixed``. Also the geometry-only baseline (SE(3)-Assembly / TwoByTwo family).

Translation. The encoder centres each cloud, so the head predicts ``v``, the offset of the
assembled moving part's centroid from the fixed cloud's centroid (fixed frame), and the
model returns ``t = c_f + v - R c_m`` (``c_f``, ``c_m``: the input clouds' centroids), which
places ``X_m @ R.T + t`` with its centroid at ``c_f + v``.

Heads (``WarmupPoseConfig.head``, ``params.warmup.head``):

- ``mlp``: a plain MLP on the flattened ``[C, F_fixed]`` -> ``v`` and the two rotation
  columns (Gram-Schmidt). Not equivariant.
- ``kabsch`` (the equivariant read-out DESIGN 5 suggests): gated VN read-outs turn ``C``
  (moving frame) and ``F_fixed`` (fixed frame) into ``K`` matched 3-vectors each, as
  combinations of the feature vectors whose weights an MLP computes from rotation
  invariants of both clouds; ``R`` is their least-squares alignment (SVD, determinant +1),
  and ``v`` a gated read-out of ``[F_fixed, C @ R.T]`` (both in the fixed frame).
- ``frames``: the same read-outs with ``K = 2``; ``R`` maps the Gram-Schmidt frame of the
  two moving vectors onto that of the two fixed ones (no SVD in the gradient).

With ``kabsch`` and ``frames``, rotating or moving either input cloud transforms the
predicted pose exactly as it transforms the label.

``save_pretrained(dir)`` / ``from_pretrained(dir)`` follow the transformers contract:
``config.json`` + ``model.safetensors``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import nn

from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9
from assemlm.geometry.rotations import gram_schmidt, kabsch
from assemlm.model.encoders import EncoderConfig, build_encoder, correlation, encode_pair
from assemlm.model.pretrained import load_config, load_weights, save_pretrained


class WarmupPoseConfig(BaseModel):
    """The warm-up model: its encoder and its pose head."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    encoder: EncoderConfig = EncoderConfig()
    head: Literal["mlp", "kabsch", "frames"] = "mlp"
    vectors: int = Field(default=16, ge=3, le=1024, description="K matched vectors (kabsch head).")
    hidden: int = Field(default=256, ge=8, le=16384, description="MLP head hidden width.")
    relative_position: bool = Field(
        default=False,
        description="The head also sees d = c_m - c_f (the input clouds' centroid offset) and predicts "
        "v = d + a correction. Meaningful when both clouds share a frame (the `local` policy); breaks "
        "the exact equivariance to independent motions of the two clouds.",
    )

    @classmethod
    def from_params(cls, params: Any, encoder_kind: str | None = None) -> WarmupPoseConfig:
        """From ``params.model`` (encoder) and ``params.warmup`` (head); ``encoder_kind``
        overrides ``params.model.encoder`` (the non-equivariant ablation)."""
        encoder = EncoderConfig.from_params(params)
        if encoder_kind is not None:
            encoder = encoder.model_copy(update={"kind": encoder_kind})
        w = params.warmup
        return cls(encoder=encoder, head=w.head, vectors=w.vectors, hidden=w.hidden,
                   relative_position=w.relative_position)


class _GatedVectors(nn.Module):
    """An equivariant read-out of VN features ``X (B, c_in, 3) -> (B, c_out, 3)``: each output
    is a combination of the input vectors, ``out_k = sum_j W_kj X_j``, with weights ``W =
    W_0 + MLP(s)`` that depend on invariants ``s (B, d)``; rotating ``X`` rotates the output."""

    def __init__(self, d_invariant: int, c_in: int, c_out: int, hidden: int) -> None:
        super().__init__()
        self.c_in, self.c_out = c_in, c_out
        self.base = nn.Parameter(torch.randn(c_out, c_in) / c_in**0.5)
        self.gate = nn.Sequential(nn.Linear(d_invariant, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, c_out * c_in))
        nn.init.zeros_(self.gate[-1].weight)
        nn.init.zeros_(self.gate[-1].bias)

    def forward(self, s: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
        W = self.base + self.gate(s).view(-1, self.c_out, self.c_in) / self.c_in**0.5
        return W @ X


def invariants(F: torch.Tensor, G: torch.Tensor) -> torch.Tensor:
    """Per-cloud rotation invariants ``(B, 2 f)``: the mean row of ``G`` and the norms of the
    rows of ``F``."""
    return torch.cat([G.mean(dim=1), F.norm(dim=-1)], dim=-1)


def frame_rotation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The rotation taking the Gram-Schmidt frame of ``a[:, :2]`` (moving) onto that of
    ``b[:, :2]`` (fixed): ``R = F_b F_a^T`` for vectors ``(B, K >= 2, 3)``."""
    F_a = gram_schmidt(a[:, 0], a[:, 1])
    F_b = gram_schmidt(b[:, 0], b[:, 1])
    return F_b @ F_a.transpose(1, 2)


class WarmupPoseModel(nn.Module):
    """``forward(fixed (B, N, 3), moving (B, M, 3)) -> pose9 (B, 9)`` in the fixed input frame."""

    def __init__(self, config: WarmupPoseConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = build_encoder(config.encoder)
        f, h = config.encoder.width, config.hidden
        if config.head == "mlp":
            # The MLP's output is a correction of v = d, R = I.
            self.register_buffer("identity_pose", torch.tensor([0.0, 0, 0, 1, 0, 0, 0, 1, 0]), persistent=False)
            self.mlp = nn.Sequential(
                nn.Linear(2 * f * 3 + 3, h), nn.LeakyReLU(0.2),
                nn.Linear(h, h), nn.LeakyReLU(0.2),
                nn.Linear(h, 9),
            )
            # Start at v = d, R = I: the identity prediction with relative_position (or centred
            # clouds, as under so3).
            nn.init.zeros_(self.mlp[-1].weight)
            nn.init.zeros_(self.mlp[-1].bias)
        else:
            k = config.vectors if config.head == "kabsch" else 2
            self.norm = nn.LayerNorm(4 * f)
            self.moving_vectors = _GatedVectors(4 * f, f, k, h)
            self.fixed_vectors = _GatedVectors(4 * f, f, k, h)
            self.offset = _GatedVectors(4 * f, 2 * f, 1, h)

    def forward(self, fixed: torch.Tensor, moving: torch.Tensor) -> torch.Tensor:
        c_f, c_m = fixed.mean(dim=1), moving.mean(dim=1)
        F_f, G_f, F_m, G_m = encode_pair(self.encoder, fixed, moving)
        C = correlation(G_f, F_m)
        d = c_m - c_f if self.config.relative_position else torch.zeros_like(c_f)
        if self.config.head == "mlp":
            raw = self.mlp(torch.cat([C.flatten(1), F_f.flatten(1), d], dim=1)) + self.identity_pose
            v, R = d + raw[:, :3], gram_schmidt(raw[:, 3:6], raw[:, 6:9])
        else:
            s = self.norm(torch.cat([invariants(F_f, G_f), invariants(F_m, G_m)], dim=-1))
            a, b = self.moving_vectors(s, C), self.fixed_vectors(s, F_f)
            R = kabsch(a, b) if self.config.head == "kabsch" else frame_rotation(a, b)
            v = d + self.offset(s, torch.cat([F_f, C @ R.transpose(1, 2)], dim=1))[:, 0]
        t = c_f + v - (R @ c_m[:, :, None])[:, :, 0]
        return pose9_from_rt(R, t)

    @torch.no_grad()
    def predict(self, fixed: np.ndarray, moving: np.ndarray, batch_size: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """Poses for clouds ``fixed (B, N, 3)``, ``moving (B, M, 3)`` (any float dtype), in eval
        mode, ``batch_size`` at a time on the model's device: ``R (B, 3, 3)``, ``t (B, 3)``
        float64 numpy. Restores the training mode afterwards."""
        was_training = self.training
        self.eval()
        device = next(self.parameters()).device
        dtype = next(self.parameters()).dtype
        poses = []
        for start in range(0, len(fixed), batch_size):
            f = torch.as_tensor(np.asarray(fixed[start:start + batch_size]), dtype=dtype, device=device)
            m = torch.as_tensor(np.asarray(moving[start:start + batch_size]), dtype=dtype, device=device)
            poses.append(self(f, m).double().cpu())
        self.train(was_training)
        R, t = rt_from_pose9(torch.cat(poses) if poses else torch.zeros(0, 9, dtype=torch.float64))
        return R.numpy(), t.numpy()

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write ``config.json`` and ``model.safetensors`` into ``directory`` (created)."""
        return save_pretrained(self, self.config, directory)

    @classmethod
    def from_pretrained(cls, directory: str | Path, map_location: str | torch.device = "cpu") -> WarmupPoseModel:
        """Load a :meth:`save_pretrained` directory; a missing or mismatched file is a clear
        ``ValueError`` naming it."""
        config = load_config(WarmupPoseConfig, directory, "warm-up checkpoint")
        return load_weights(cls(config), directory, map_location)
