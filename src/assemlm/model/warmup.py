"""The geometry warm-up model (DESIGN 5, stage 1): the point encoder and a head that regresses
the 9D pose of the moving part in the fixed input frame, from ``C = G_fixed @ F_moving`` and
``F_fixed``. Also the geometry-only baseline (SE(3)-Assembly / TwoByTwo family).

Translation. The encoder centres each cloud, so the head predicts ``v``, the offset of the
assembled moving part's centroid from the fixed cloud's centroid (fixed frame), and the
model returns ``t = c_f + v - R c_m`` (``c_f``, ``c_m``: the input clouds' centroids), which
places ``X_m @ R.T + t`` with its centroid at ``c_f + v``.

Heads (``WarmupPoseConfig.head``, ``params.warmup.head``; plug-ins registered in
:mod:`assemlm.model.heads`, one module each):

- ``mlp``: a plain MLP on the flattened ``[C, F_fixed]`` -> ``v`` and the two rotation
  columns (Gram-Schmidt). Not equivariant.
- ``kabsch`` (the equivariant read-out DESIGN 5 suggests): gated VN read-outs turn ``C``
  (moving frame) and ``F_fixed`` (fixed frame) into ``K`` matched 3-vectors each, as
  combinations of the feature vectors whose weights an MLP computes from rotation
  invariants of both clouds; ``R`` is their least-squares alignment (SVD, determinant +1),
  and ``v`` a gated read-out of ``[F_fixed, C @ R.T]`` (both in the fixed frame).
- ``frames``: the same read-outs with ``K = 2``; ``R`` maps the Gram-Schmidt frame of the
  two moving vectors onto that of the two fixed ones (no SVD in the gradient).
- ``points``: a read-out of the encoder's per-point features ``V`` (its graph blocks'
  outputs, before pooling) instead of the pooled ``C`` and ``F_fixed``. Each point gets
  rotation-invariant descriptors (the Gram matrix of ``d`` learned VN combinations of its
  features, their projections on its centred position, its distance from the centroid);
  MLPs on the descriptors and on the clouds' pooled descriptors give, for ``K`` anchors,
  softmax weights over the fixed cloud's points and over the moving cloud's. ``v`` is a
  weighted mean of the anchors, each a weighted mean of fixed points plus a learned multiple
  of a second weighted mean direction (so it can leave the fixed part's hull, e.g. a leg
  below a seat). ``R`` aligns weighted means of the moving cloud with weighted means of the
  fixed one (weighted Kabsch), from the same descriptors detached: only the translation
  loss trains the encoder (a rotation gradient hundreds of times the translation gradient
  at initialization dominated it with the ``kabsch`` head; see
  :class:`~assemlm.model.heads.points.PointPoseHead`).
  The encoder's point layer and ``G`` head are not used, so this warm-up does not train
  them (SFT does). Options: ``global_axes`` adds each point's coordinates along the cloud's
  mean VN combinations (where the point lies in the whole part, not only around it);
  ``cross_attention`` lets each fixed point attend over the moving cloud's point descriptors
  before its weights are computed (otherwise the moving part enters only pooled);
  ``contact`` adds a per-point contact logit on both clouds (trained by the stage's contact
  loss, :func:`assemlm.geometry.losses.contact_loss`), and the fixed points' logits join
  their descriptors for the translation weights: dense supervision of where the parts touch;
  ``vector_offsets`` lets each anchor move along the VN vectors of the points it weights
  (directions such as the surface normal there, which a mean of points cannot give).

With ``kabsch``, ``frames`` and ``points``, rotating or moving either input cloud transforms
the predicted pose exactly as it transforms the label (VN-DGCNN encoder). The ``points``
head's offset ``v`` is also mirrored with a mirrored fixed cloud (Vector Neuron features and
its descriptors cannot tell mirror images apart; the other heads' offsets go through a
rotation of determinant +1), so a fixed cloud with a mirror symmetry hides the offset's
component along the mirror's normal (``mirror-symmetry-floor`` in the evaluation).

Options measured without gain and used by no profile have left the head (``chiral``
triple-product descriptors, ``self_attention`` over the fixed points): a saved config that
has them at their old defaults still loads; one that switched them on is refused by name.

``save_pretrained(dir)`` / ``from_pretrained(dir)`` follow the transformers contract:
``config.json`` + ``model.safetensors``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import Field, field_validator, model_validator
from torch import nn

from assemlm.config import PoseHeadSettings
from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9
from assemlm.model.encoders import EncoderConfig, build_encoder
from assemlm.model.heads import HEADS
from assemlm.model.pretrained import load_config, load_weights, save_pretrained

#: Options that left the ``points`` head, with the value that meant "off".
REMOVED_OPTIONS = {"chiral": False, "self_attention": 0}


class WarmupPoseConfig(PoseHeadSettings):
    """The warm-up model: its pose head (the fields of :class:`~assemlm.config.PoseHeadSettings`,
    as ``params.warmup`` has them), its encoder, and whether the head predicts contacts."""

    encoder: EncoderConfig = EncoderConfig()
    contact: bool = Field(
        default=False,
        description="Points head: a contact logit per point of each cloud (invariant), returned by "
        "forward(..., return_contacts=True) for the contact loss; the fixed points' logits also "
        "feed the translation weights.",
    )

    @model_validator(mode="before")
    @classmethod
    def _removed_options(cls, data: Any) -> Any:
        """Drop removed options saved at their old defaults (no effect); refuse them otherwise."""
        if not isinstance(data, dict):
            return data
        data = dict(data)
        for name, default in REMOVED_OPTIONS.items():
            if name in data and data.pop(name) != default:
                raise ValueError(
                    f"{name}: this option was removed (measured no gain); a model trained with it "
                    f"needs an earlier version of the project"
                )
        return data

    @field_validator("head")
    @classmethod
    def _registered_head(cls, name: str) -> str:
        if name not in HEADS:
            raise ValueError(f"unknown head {name!r}; registered: {sorted(HEADS)}")
        return name

    @model_validator(mode="after")
    def _contact_needs_points_head(self) -> WarmupPoseConfig:
        if self.contact and self.head != "points":
            raise ValueError(f"contact needs head 'points', got head {self.head!r}")
        return self

    @classmethod
    def from_params(cls, params: Any, encoder_kind: str | None = None) -> WarmupPoseConfig:
        """From ``params.model`` (encoder) and ``params.warmup`` (head); ``encoder_kind``
        overrides ``params.model.encoder`` (the non-equivariant ablation)."""
        encoder = EncoderConfig.from_params(params)
        if encoder_kind is not None:
            encoder = encoder.model_copy(update={"kind": encoder_kind})
        w = params.warmup
        head = w.model_dump(include=set(PoseHeadSettings.model_fields))
        return cls(encoder=encoder, contact=w.contact_loss_weight > 0, **head)


class WarmupPoseModel(nn.Module):
    """``forward(fixed (B, N, 3), moving (B, M, 3)) -> pose9 (B, 9)`` in the fixed input frame."""

    def __init__(self, config: WarmupPoseConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = build_encoder(config.encoder)
        self.head = HEADS[config.head](config)
        self.register_load_state_dict_pre_hook(self._legacy_head_keys)

    def _legacy_head_keys(self, module, state_dict, prefix, *_) -> None:
        """Rename the head's weights of a model saved before heads were plug-ins (kept at the
        model's top level) to their place under ``head.``, in ``state_dict``."""
        for old, new in self.head.legacy_prefixes.items():
            for key in [k for k in state_dict if k.startswith(prefix + old)]:
                state_dict[f"{prefix}head.{new}{key[len(prefix + old) :]}"] = state_dict.pop(key)

    def forward(
        self, fixed: torch.Tensor, moving: torch.Tensor, return_contacts: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``pose9 (B, 9)``; with ``return_contacts`` (a ``contact`` head) also the contact
        logits of the fixed and the moving points, ``(B, N)`` and ``(B, M)``."""
        if return_contacts and not self.config.contact:
            raise ValueError("return_contacts needs a model built with contact=True (warmup.contact_loss_weight > 0)")
        c_f, c_m = fixed.mean(dim=1), moving.mean(dim=1)
        d = c_m - c_f if self.config.relative_position else torch.zeros_like(c_f)
        R, v, contacts = self.head(self.encoder, fixed, moving, d)
        pose9 = self._pose(R, v, c_f, c_m)
        return (pose9, *contacts) if return_contacts else pose9

    @staticmethod
    def _pose(R: torch.Tensor, v: torch.Tensor, c_f: torch.Tensor, c_m: torch.Tensor) -> torch.Tensor:
        """pose9 of ``R`` and ``t = c_f + v - R c_m`` (the moving centroid lands at ``c_f + v``)."""
        return pose9_from_rt(R, c_f + v - (R @ c_m[:, :, None])[:, :, 0])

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
            f = torch.as_tensor(np.asarray(fixed[start : start + batch_size]), dtype=dtype, device=device)
            m = torch.as_tensor(np.asarray(moving[start : start + batch_size]), dtype=dtype, device=device)
            poses.append(self(f, m).double().cpu())
        self.train(was_training)
        R, t = rt_from_pose9(torch.cat(poses) if poses else torch.zeros(0, 9, dtype=torch.float64))
        return R.numpy(), t.numpy()

    def save_pretrained(self, directory: str | Path, weights_dtype: torch.dtype | None = None) -> Path:
        """Write ``config.json`` and ``model.safetensors`` into ``directory`` (created);
        ``weights_dtype`` stores the floating weights in that dtype (a smaller release)."""
        return save_pretrained(self, self.config, directory, weights_dtype)

    @classmethod
    def from_pretrained(cls, directory: str | Path, map_location: str | torch.device = "cpu") -> WarmupPoseModel:
        """Load a :meth:`save_pretrained` directory; a missing or mismatched file is a clear
        ``ValueError`` naming it."""
        config = load_config(WarmupPoseConfig, directory, "warm-up checkpoint")
        return load_weights(cls(config), directory, map_location)
