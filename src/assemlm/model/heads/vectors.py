"""The ``kabsch`` and ``frames`` heads (the equivariant read-out DESIGN 5 suggests): gated VN
read-outs turn ``C = G_fixed @ F_moving`` (moving frame) and ``F_fixed`` (fixed frame) into
``K`` matched 3-vectors each, as combinations of the feature vectors whose weights an MLP
computes from rotation invariants of both clouds. ``kabsch``: ``R`` is their least-squares
alignment (SVD, determinant +1) of ``K = warmup.vectors`` pairs; ``frames``: ``K = 2``, and
``R`` maps the Gram-Schmidt frame of the two moving vectors onto that of the two fixed ones
(no SVD in the gradient). ``v`` is a gated read-out of ``[F_fixed, C @ R.T]`` (both in the
fixed frame)."""

from __future__ import annotations

import torch
from torch import nn

from assemlm.geometry.rotations import gram_schmidt, kabsch
from assemlm.model.encoders import correlation, encode_pair
from assemlm.model.heads.base import HeadOutput, PoseHead


class GatedVectors(nn.Module):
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


class MatchedVectorsHead(PoseHead):
    legacy_prefixes = {p: p for p in ("norm.", "moving_vectors.", "fixed_vectors.", "offset.")}

    def __init__(self, config) -> None:
        super().__init__(config)
        f, h = config.encoder.width, config.hidden
        k = config.vectors if config.head == "kabsch" else 2
        self.norm = nn.LayerNorm(4 * f)
        self.moving_vectors = GatedVectors(4 * f, f, k, h)
        self.fixed_vectors = GatedVectors(4 * f, f, k, h)
        self.offset = GatedVectors(4 * f, 2 * f, 1, h)

    def forward(self, encoder: nn.Module, fixed: torch.Tensor, moving: torch.Tensor, d: torch.Tensor) -> HeadOutput:
        F_f, G_f, F_m, G_m = encode_pair(encoder, fixed, moving)
        C = correlation(G_f, F_m)
        s = self.norm(torch.cat([invariants(F_f, G_f), invariants(F_m, G_m)], dim=-1))
        a, b = self.moving_vectors(s, C), self.fixed_vectors(s, F_f)
        R = kabsch(a, b) if self.config.head == "kabsch" else frame_rotation(a, b)
        return R, d + self.offset(s, torch.cat([F_f, C @ R.transpose(1, 2)], dim=1))[:, 0], None


HEADS = {"kabsch": MatchedVectorsHead, "frames": MatchedVectorsHead}
