"""The contract of a warm-up pose head (:mod:`assemlm.model.heads`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import torch
from torch import nn

if TYPE_CHECKING:
    from assemlm.model.warmup import WarmupPoseConfig

#: ``(R (B, 3, 3), v (B, 3), contacts)``: ``v`` is the assembled moving centroid's offset from
#: the fixed cloud's centroid (fixed frame); ``contacts`` the fixed and moving points' contact
#: logits ``((B, N), (B, M))`` of a head built with ``contact``, else None.
HeadOutput = tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]


class PoseHead(nn.Module):
    """A pose head: built from the model's :class:`~assemlm.model.warmup.WarmupPoseConfig`,
    it runs the encoder on both clouds and reads out the rotation and the centroid offset.

    ``forward(encoder, fixed (B, N, 3), moving (B, M, 3), d (B, 3)) -> HeadOutput``, with
    ``d`` the clouds' centroid offset under ``relative_position`` (zeros otherwise), which the
    head's ``v`` includes. ``legacy_prefixes`` maps the state-dict prefixes under which models
    saved before heads were plug-ins kept this head's weights to their prefixes under
    ``head.`` (so those models still load)."""

    legacy_prefixes: ClassVar[dict[str, str]] = {}

    def __init__(self, config: WarmupPoseConfig) -> None:
        super().__init__()
        self.config = config
