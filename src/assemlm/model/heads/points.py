"""The ``points`` head: a read-out of the encoder's per-point features ``V`` (its graph
blocks' outputs, before pooling) instead of the pooled ``C`` and ``F_fixed``; see
:class:`PointPoseHead` and the module docstring of :mod:`assemlm.model.warmup`."""

from __future__ import annotations

import torch
from torch import nn

from assemlm.geometry.rotations import kabsch
from assemlm.model.encoders import centre, encode_pair_points
from assemlm.model.heads.base import HeadOutput, PoseHead
from assemlm.model.vn import VNLinear

#: Scale of the point heads' softmax logits: sharp enough at initialization that anchors
#: start near single points rather than all at the centroid.
_SOFTMAX_SCALE = 10.0


class PointDescriptors(nn.Module):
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
        self,
        channels: int,
        equivariant: bool,
        d: int,
        global_axes: bool = False,
        vectors: bool = False,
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


class CrossAttention(nn.Module):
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
            self._split(self.query(q_f)), self._split(self.key(q_m)), self._split(self.value(q_m))
        )
        return out.transpose(1, 2).reshape(B, N, self.heads * self.head_dim)


def _point_mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(d_in, hidden),
        nn.LeakyReLU(0.2),
        nn.Linear(hidden, hidden),
        nn.LeakyReLU(0.2),
        nn.Linear(hidden, d_out),
    )


class PointPoseHead(nn.Module):
    """The ``points`` head (see the module docstring): per-point features of both clouds ->
    ``R (B, 3, 3)`` and ``v (B, 3)`` (fixed frame, relative to the fixed centroid).

    The rotation branch reads the descriptors detached: its gradient (through the weighted
    Kabsch of means that start close together) was about 6,000 times the translation's at
    initialization on the medium data, and through the shared descriptors and encoder it
    would decide every update. So translation trains the encoder; the rotation branch learns
    its own weights on top of it."""

    def __init__(
        self,
        channels: int,
        equivariant: bool,
        anchors: int,
        hidden: int,
        d: int,
        global_axes: bool = False,
        cross_attention: int = 0,
        contact: bool = False,
        vector_offsets: bool = False,
    ) -> None:
        super().__init__()
        self.anchors = anchors
        self.describe = PointDescriptors(channels, equivariant, d, global_axes, vector_offsets)
        D = self.describe.size
        self.context = nn.Sequential(nn.Linear(2 * D, hidden), nn.LeakyReLU(0.2))
        self.cross = CrossAttention(D, cross_attention) if cross_attention else None
        D_read = D + cross_attention * CrossAttention.head_dim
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
    def _means(
        cls, logits: nn.Module, q: torch.Tensor, own: torch.Tensor, other: torch.Tensor, p: torch.Tensor
    ) -> torch.Tensor:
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
        self,
        q_f: torch.Tensor,
        g_f: torch.Tensor,
        p_f: torch.Tensor,
        q_m: torch.Tensor,
        g_m: torch.Tensor,
        p_m: torch.Tensor,
    ) -> torch.Tensor:
        """Weighted Kabsch of matched weighted means of the two clouds (descriptors ``q``,
        contexts ``g``, centred points ``p``), each set centred on its weighted mean."""
        a = self._means(self.rotation_moving_logits, q_m, g_m, g_f, p_m)
        b = self._means(self.rotation_fixed_logits, q_f, g_f, g_m, p_f)
        w = self.rotation_weight_logits(torch.cat([g_f, g_m], dim=-1)).softmax(dim=-1)[..., None]
        a = a - (w * a).sum(dim=1, keepdim=True)
        b = b - (w * b).sum(dim=1, keepdim=True)
        return kabsch(w.sqrt() * a, w.sqrt() * b)


class PointsHead(PoseHead):
    """:class:`PointPoseHead` on the encoder's per-point features of both clouds."""

    legacy_prefixes = {"point_head.": "read."}

    def __init__(self, config) -> None:
        super().__init__(config)
        enc = config.encoder
        self.read = PointPoseHead(
            enc.channels * len(enc.block_layers),
            enc.kind == "vn_dgcnn",
            config.vectors,
            config.hidden,
            config.point_descriptors,
            config.global_axes,
            config.cross_attention,
            config.contact,
            config.vector_offsets,
        )

    def forward(self, encoder: nn.Module, fixed: torch.Tensor, moving: torch.Tensor, d: torch.Tensor) -> HeadOutput:
        _, _, V_f, _, _, V_m = encode_pair_points(encoder, fixed, moving)
        R, v, contacts = self.read(V_f, centre(fixed), V_m, centre(moving))
        return R, d + v, contacts


HEADS = {"points": PointsHead}
