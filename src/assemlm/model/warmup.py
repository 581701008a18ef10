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
  at initialization dominated it with the ``kabsch`` head; see :class:`_PointPoseHead`).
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
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator
from torch import nn

from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9
from assemlm.geometry.rotations import gram_schmidt, kabsch
from assemlm.model.encoders import EncoderConfig, build_encoder, centre, correlation, encode_pair, encode_pair_points
from assemlm.model.pretrained import load_config, load_weights, save_pretrained
from assemlm.model.vn import VNLinear

#: Options that left the ``points`` head, with the value that meant "off".
REMOVED_OPTIONS = {"chiral": False, "self_attention": 0}


class WarmupPoseConfig(BaseModel):
    """The warm-up model: its encoder and its pose head."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    encoder: EncoderConfig = EncoderConfig()
    head: Literal["mlp", "kabsch", "frames", "points"] = "mlp"
    vectors: int = Field(default=16, ge=3, le=1024, description="K matched vectors (kabsch head) or anchors (points head).")
    point_descriptors: int = Field(
        default=8, ge=1, le=64, description="d VN combinations per point (points head): d^2 + d + 1 invariants."
    )
    hidden: int = Field(default=256, ge=8, le=16384, description="MLP head hidden width.")
    global_axes: bool = Field(
        default=False,
        description="Points head: add each point's projections <Ubar_i, p> on the cloud's mean VN "
        "combinations and their Gram matrix <Ubar_i, Ubar_j> (d + d^2 invariants).",
    )
    cross_attention: int = Field(
        default=0, ge=0, le=64,
        description="Points head: heads of an attention by which each fixed point reads the moving "
        "cloud's point descriptors (invariant); 0: off.",
    )
    contact: bool = Field(
        default=False,
        description="Points head: a contact logit per point of each cloud (invariant), returned by "
        "forward(..., return_contacts=True) for the contact loss; the fixed points' logits also "
        "feed the translation weights.",
    )
    vector_offsets: bool = Field(
        default=False,
        description="Points head: each anchor also moves along a learned combination of the d "
        "vectors U of the fixed points it weights (equivariant; local directions such as a surface "
        "normal), the coefficients from both clouds' contexts.",
    )
    relative_position: bool = Field(
        default=False,
        description="The head also sees d = c_m - c_f (the input clouds' centroid offset) and predicts "
        "v = d + a correction. Meaningful when both clouds share a frame (the `local` policy); breaks "
        "the exact equivariance to independent motions of the two clouds.",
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
                raise ValueError(f"{name}: this option was removed (measured no gain); a model trained with it "
                                 f"needs an earlier version of the project")
        return data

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
        return cls(encoder=encoder, head=w.head, vectors=w.vectors, hidden=w.hidden,
                   point_descriptors=w.point_descriptors, global_axes=w.global_axes,
                   cross_attention=w.cross_attention,
                   contact=w.contact_loss_weight > 0,
                   vector_offsets=w.vector_offsets, relative_position=w.relative_position)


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


#: Scale of the point heads' softmax logits: sharp enough at initialization that anchors
#: start near single points rather than all at the centroid.
_SOFTMAX_SCALE = 10.0


class _PointDescriptors(nn.Module):
    """Per-point descriptors ``(B, N, D)`` from per-point encoder features ``V`` and the
    centred points ``p (B, N, 3)``. VN features ``V (B, c, 3, N)``: ``U = W V`` (``d`` VN
    channels), then the Gram matrix ``<U_i, U_j>`` (``d^2``), ``<U_i, p>`` (``d``) and ``|p|``,
    all invariant to rotations and reflections (``D = d^2 + d + 1``); with ``global_axes`` also ``<Ubar_i, p>`` (``d``)
    and ``<Ubar_i, Ubar_j>`` (``d^2``, the same for every point), ``Ubar`` the mean of ``U``
    over the cloud: the point's coordinates along axes of the whole part. Scalar features
    ``V (B, c, N)`` (DGCNN): a linear map of ``[V, p]`` to ``D - 1`` numbers (with
    ``global_axes``, ``d + d^2`` of them are the cloud's mean of such a map) and ``|p|`` (not
    invariant). Layer-normed. :meth:`with_vectors` also gives each point's ``d`` vectors:
    ``U`` (equivariant) or, from scalar features with ``vectors``, a linear map to ``3 d``
    numbers."""

    def __init__(
        self, channels: int, equivariant: bool, d: int, global_axes: bool = False, vectors: bool = False,
    ) -> None:
        super().__init__()
        self.equivariant, self.global_axes, self.d = equivariant, global_axes, d
        n_global = d * d + d if global_axes else 0
        self.size = d * d + d + 1 + n_global
        if equivariant:
            self.mix = VNLinear(channels, d)
        else:
            self.mix = nn.Linear(channels + 3, self.size - 1 - n_global)
            self.global_mix = nn.Linear(channels + 3, n_global) if global_axes else None
        self.norm = nn.LayerNorm(self.size)
        self.vector_mix = nn.Linear(channels + 3, 3 * d) if vectors and not equivariant else None

    def forward(self, V: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        return self.with_vectors(V, p)[0]

    def with_vectors(self, V: torch.Tensor, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The descriptors ``(B, N, D)`` and each point's ``d`` vectors ``(B, N, d, 3)``: its
        VN combinations ``U`` (they rotate with the cloud) or, from scalar features
        ``V (B, c, N)`` built with ``vectors``, a linear map of ``[V, p]`` (else None)."""
        radius = p.norm(dim=-1, keepdim=True)
        if not self.equivariant:
            x = torch.cat([V.transpose(1, 2), p], dim=-1)
            parts = [self.mix(x), radius]
            if self.global_axes:
                parts.append(self.global_mix(x).mean(dim=1, keepdim=True).expand(-1, p.shape[1], -1))
            vectors = None if self.vector_mix is None else self.vector_mix(x).view(*p.shape[:2], self.d, 3)
            return self.norm(torch.cat(parts, dim=-1)), vectors
        U = self.mix(V)  # (B, d, 3, N)
        gram = torch.einsum("bixn,bjxn->bnij", U, U)
        along = torch.einsum("bixn,bnx->bni", U, p)
        parts = [gram.flatten(2), along, radius]
        if self.global_axes:
            axes = U.mean(dim=-1)  # (B, d, 3)
            parts.append(torch.einsum("bix,bnx->bni", axes, p))
            axes_gram = torch.einsum("bix,bjx->bij", axes, axes).flatten(1)
            parts.append(axes_gram[:, None].expand(-1, p.shape[1], -1))
        return self.norm(torch.cat(parts, dim=-1)), U.permute(0, 3, 1, 2)


class _CrossAttention(nn.Module):
    """Each fixed point reads the moving cloud: multi-head attention from fixed-point
    descriptors ``q_f (B, N, D)`` over the moving cloud's point descriptors ``q_m (B, M, D)``;
    returns ``(B, N, heads * 16)``. Invariant inputs give invariant outputs."""

    head_dim = 16

    def __init__(self, d_in: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.query = nn.Linear(d_in, heads * self.head_dim)
        self.key = nn.Linear(d_in, heads * self.head_dim)
        self.value = nn.Linear(d_in, heads * self.head_dim)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, L, heads * head_dim)`` -> ``(B, heads, L, head_dim)``."""
        return x.view(x.shape[0], x.shape[1], self.heads, self.head_dim).transpose(1, 2)

    def forward(self, q_f: torch.Tensor, q_m: torch.Tensor) -> torch.Tensor:
        B, N, _ = q_f.shape
        out = nn.functional.scaled_dot_product_attention(
            self._split(self.query(q_f)), self._split(self.key(q_m)), self._split(self.value(q_m)))
        return out.transpose(1, 2).reshape(B, N, self.heads * self.head_dim)


def _point_mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(d_in, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, hidden), nn.LeakyReLU(0.2), nn.Linear(hidden, d_out)
    )


class _PointPoseHead(nn.Module):
    """The ``points`` head (see the module docstring): per-point features of both clouds ->
    ``R (B, 3, 3)`` and ``v (B, 3)`` (fixed frame, relative to the fixed centroid).

    The rotation branch reads the descriptors detached: its gradient (through the weighted
    Kabsch of means that start close together) was about 6,000 times the translation's at
    initialization on the medium data, and through the shared descriptors and encoder it
    would decide every update. So translation trains the encoder; the rotation branch learns
    its own weights on top of it."""

    def __init__(
        self, channels: int, equivariant: bool, anchors: int, hidden: int, d: int, global_axes: bool = False,
        cross_attention: int = 0, contact: bool = False, vector_offsets: bool = False,
    ) -> None:
        super().__init__()
        self.anchors = anchors
        self.describe = _PointDescriptors(channels, equivariant, d, global_axes, vector_offsets)
        D = self.describe.size
        self.context = nn.Sequential(nn.Linear(2 * D, hidden), nn.LeakyReLU(0.2))
        self.cross = _CrossAttention(D, cross_attention) if cross_attention else None
        D_read = D + cross_attention * _CrossAttention.head_dim
        if contact:
            self.fixed_contact = _point_mlp(D_read + 2 * hidden, hidden, 1)
            self.moving_contact = _point_mlp(D + 2 * hidden, hidden, 1)
        self.contact = contact
        self.fixed_logits = _point_mlp(D_read + int(contact) + 2 * hidden, hidden, 2 * anchors)
        self.anchor_logits = nn.Linear(2 * hidden, anchors)
        self.gain = nn.Linear(2 * hidden, anchors)
        # The second direction starts switched off: anchors start inside the fixed part.
        nn.init.zeros_(self.gain.weight)
        nn.init.zeros_(self.gain.bias)
        self.rotation_moving_logits = _point_mlp(D + 2 * hidden, hidden, anchors)
        self.rotation_fixed_logits = _point_mlp(D + 2 * hidden, hidden, anchors)
        self.rotation_weight_logits = nn.Linear(2 * hidden, anchors)
        self.offset_coefficients = None
        if vector_offsets:
            # Zero at the start: the anchors start as without the option.
            self.offset_coefficients = nn.Linear(2 * hidden, anchors * d)
            nn.init.zeros_(self.offset_coefficients.weight)
            nn.init.zeros_(self.offset_coefficients.bias)

    @staticmethod
    def _with_context(q: torch.Tensor, own: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
        """Per-point descriptors ``q (B, N, D)`` with both clouds' contexts ``(B, h)`` appended."""
        n = q.shape[1]
        return torch.cat([q, own[:, None].expand(-1, n, -1), other[:, None].expand(-1, n, -1)], dim=-1)

    @classmethod
    def _weights(cls, logits: nn.Module, q: torch.Tensor, own: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
        """Softmax weights ``(B, out, N)`` over the points from ``logits([q, own context, other context])``."""
        return (_SOFTMAX_SCALE * logits(cls._with_context(q, own, other))).softmax(dim=1).transpose(1, 2)

    @classmethod
    def _means(cls, logits: nn.Module, q: torch.Tensor, own: torch.Tensor, other: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        """Weighted means ``(B, out, 3)`` of the points ``p (B, N, 3)`` (weights: :meth:`_weights`)."""
        return cls._weights(logits, q, own, other) @ p

    def forward(
        self, V_f: torch.Tensor, p_f: torch.Tensor, V_m: torch.Tensor, p_m: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
        """``R (B, 3, 3)``, ``v (B, 3)`` and, with ``contact``, the contact logits of the fixed
        and the moving points ``((B, N), (B, M))`` (else None)."""
        (q_f, vectors_f), q_m = self.describe.with_vectors(V_f, p_f), self.describe(V_m, p_m)
        g_f = self.context(torch.cat([q_f.mean(dim=1), q_f.amax(dim=1)], dim=-1))
        g_m = self.context(torch.cat([q_m.mean(dim=1), q_m.amax(dim=1)], dim=-1))
        g = torch.cat([g_f, g_m], dim=-1)
        q_read = q_f if self.cross is None else torch.cat([q_f, self.cross(q_f, q_m)], dim=-1)
        contacts = None
        if self.contact:
            contact_f = self.fixed_contact(self._with_context(q_read, g_f, g_m))  # (B, N, 1)
            contact_m = self.moving_contact(self._with_context(q_m, g_m, g_f))
            contacts = (contact_f[..., 0], contact_m[..., 0])
            q_read = torch.cat([q_read, contact_f], dim=-1)
        weights = self._weights(self.fixed_logits, q_read, g_f, g_m)  # (B, 2K, N)
        points, directions = (weights @ p_f).split(self.anchors, dim=1)
        anchors = points + self.gain(g)[..., None] * directions  # (B, K, 3)
        if self.offset_coefficients is not None:
            B, K = anchors.shape[:2]
            local = (weights[:, :K] @ vectors_f.flatten(2)).view(B, K, -1, 3)
            anchors = anchors + (self.offset_coefficients(g).view(B, K, -1, 1) * local).sum(dim=2)
        v = (self.anchor_logits(g).softmax(dim=-1)[..., None] * anchors).sum(dim=1)
        return self._rotation(q_f.detach(), g_f.detach(), p_f, q_m.detach(), g_m.detach(), p_m), v, contacts

    def _rotation(
        self, q_f: torch.Tensor, g_f: torch.Tensor, p_f: torch.Tensor, q_m: torch.Tensor, g_m: torch.Tensor, p_m: torch.Tensor
    ) -> torch.Tensor:
        """Weighted Kabsch of matched weighted means of the two clouds (descriptors ``q``,
        contexts ``g``, centred points ``p``), each set centred on its weighted mean."""
        a = self._means(self.rotation_moving_logits, q_m, g_m, g_f, p_m)
        b = self._means(self.rotation_fixed_logits, q_f, g_f, g_m, p_f)
        w = self.rotation_weight_logits(torch.cat([g_f, g_m], dim=-1)).softmax(dim=-1)[..., None]
        a = a - (w * a).sum(dim=1, keepdim=True)
        b = b - (w * b).sum(dim=1, keepdim=True)
        return kabsch(w.sqrt() * a, w.sqrt() * b)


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
        elif config.head == "points":
            enc = config.encoder
            self.point_head = _PointPoseHead(
                enc.channels * len(enc.block_layers), enc.kind == "vn_dgcnn", config.vectors, h, config.point_descriptors,
                config.global_axes, config.cross_attention, config.contact, config.vector_offsets,
            )
        else:
            k = config.vectors if config.head == "kabsch" else 2
            self.norm = nn.LayerNorm(4 * f)
            self.moving_vectors = _GatedVectors(4 * f, f, k, h)
            self.fixed_vectors = _GatedVectors(4 * f, f, k, h)
            self.offset = _GatedVectors(4 * f, 2 * f, 1, h)

    def forward(
        self, fixed: torch.Tensor, moving: torch.Tensor, return_contacts: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``pose9 (B, 9)``; with ``return_contacts`` (a ``contact`` head) also the contact
        logits of the fixed and the moving points, ``(B, N)`` and ``(B, M)``."""
        if return_contacts and not self.config.contact:
            raise ValueError("return_contacts needs a model built with contact=True (warmup.contact_loss_weight > 0)")
        c_f, c_m = fixed.mean(dim=1), moving.mean(dim=1)
        d = c_m - c_f if self.config.relative_position else torch.zeros_like(c_f)
        if self.config.head == "points":
            _, _, V_f, _, _, V_m = encode_pair_points(self.encoder, fixed, moving)
            R, v, contacts = self.point_head(V_f, centre(fixed), V_m, centre(moving))
            pose9 = self._pose(R, d + v, c_f, c_m)
            return (pose9, *contacts) if return_contacts else pose9
        F_f, G_f, F_m, G_m = encode_pair(self.encoder, fixed, moving)
        C = correlation(G_f, F_m)
        if self.config.head == "mlp":
            raw = self.mlp(torch.cat([C.flatten(1), F_f.flatten(1), d], dim=1)) + self.identity_pose
            v, R = d + raw[:, :3], gram_schmidt(raw[:, 3:6], raw[:, 6:9])
        else:
            s = self.norm(torch.cat([invariants(F_f, G_f), invariants(F_m, G_m)], dim=-1))
            a, b = self.moving_vectors(s, C), self.fixed_vectors(s, F_f)
            R = kabsch(a, b) if self.config.head == "kabsch" else frame_rotation(a, b)
            v = d + self.offset(s, torch.cat([F_f, C @ R.transpose(1, 2)], dim=1))[:, 0]
        return self._pose(R, v, c_f, c_m)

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
            f = torch.as_tensor(np.asarray(fixed[start:start + batch_size]), dtype=dtype, device=device)
            m = torch.as_tensor(np.asarray(moving[start:start + batch_size]), dtype=dtype, device=device)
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
