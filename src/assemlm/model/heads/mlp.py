"""The ``mlp`` head: a plain MLP on the flattened ``[C, F_fixed, d]`` (``C = G_fixed @
F_moving``) -> a correction of ``v = d``, ``R = I`` (the rotation by Gram-Schmidt of two
columns). Not equivariant."""

from __future__ import annotations

import torch
from torch import nn

from assemlm.geometry.rotations import gram_schmidt
from assemlm.model.encoders import correlation, encode_pair
from assemlm.model.heads.base import HeadOutput, PoseHead


class MLPHead(PoseHead):
    legacy_prefixes = {"mlp.": "mlp."}

    def __init__(self, config) -> None:
        super().__init__(config)
        f, h = config.encoder.width, config.hidden
        self.register_buffer("identity_pose", torch.tensor([0.0, 0, 0, 1, 0, 0, 0, 1, 0]), persistent=False)
        self.mlp = nn.Sequential(
            nn.Linear(2 * f * 3 + 3, h),
            nn.LeakyReLU(0.2),
            nn.Linear(h, h),
            nn.LeakyReLU(0.2),
            nn.Linear(h, 9),
        )
        # Start at v = d, R = I: the identity prediction with relative_position (or centred
        # clouds, as under so3).
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, encoder: nn.Module, fixed: torch.Tensor, moving: torch.Tensor, d: torch.Tensor) -> HeadOutput:
        F_f, G_f, F_m, G_m = encode_pair(encoder, fixed, moving)
        C = correlation(G_f, F_m)
        raw = self.mlp(torch.cat([C.flatten(1), F_f.flatten(1), d], dim=1)) + self.identity_pose
        return gram_schmidt(raw[:, 3:6], raw[:, 6:9]), d + raw[:, :3], None


HEADS = {"mlp": MLPHead}
