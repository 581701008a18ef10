"""Point encoders: VN-DGCNN (equivariant) and a plain DGCNN (the "w/o equivariant" ablation).

Both map a batch of clouds ``P (B, N, 3)`` (canonical units, rows are points, DESIGN 3) to
an :class:`EncoderOutput`: ``F (B, f, 3)`` and ``G (B, f, f)``. For VN-DGCNN

- ``F(P @ R.T + t) = F(P) @ R.T`` (equivariant; translations drop out because every cloud
  is centred on its mean first),
- ``G(P @ R.T + t) = G(P)`` (invariant),

exactly up to float rounding, for any rotation ``R`` (also a different one per cloud), in
eval mode and in train mode (batch norm acts on vector norms only). (Rounding matters in
two places: a kNN graph is discontinuous where two neighbours tie, and the VN nonlinearities
divide by the length of a vector, which amplifies rounding when that length is ~0. Float64
errors are ~1e-11; float32 typically ~1e-5, see ``self_loop``.) The DGCNN baseline has
the same inputs, outputs, head and graph structure but scalar features, so neither property
holds; that is the point of the ablation.

Architecture (VN-DGCNN as in SE(3)-Assembly / TwoByTwo, widths from :class:`EncoderConfig`):

1. Graph blocks (default ``block_layers = (2, 2, 1)``, ``channels = 21`` = 64 // 3 VN
   channels): each builds a kNN graph (``k`` neighbours; the point itself only with
   ``self_loop``, see below), applies its first
   :class:`VNLinearLeakyReLU` to the edge features ``[x_j - x_i, x_i]`` (computed as
   ``W1 x_j + (W2 - W1) x_i``, never materialized), the block's further layers on the
   edges, then the mean over the ``k`` neighbours. With ``graph = "dynamic"`` (default, as
   in DGCNN and the public VN-DGCNN) block 1's graph is on the coordinates and each later
   block's on the current features (distance over all ``3 C`` numbers: invariant); with
   ``"static"`` every block reuses the coordinate graph (one kNN per forward).
2. A point layer (VN linear + batch norm + leaky-ReLU with one shared direction) on the
   concatenated block outputs, to ``f`` channels, then the mean over the ``N`` points:
   ``F (B, f, 3)``. With ``concat_global_mean`` it outputs ``f / 2`` channels and appends
   their mean over the points before pooling, as the public code does; the two halves of
   ``F`` are then equal.
3. Head (definition of ``G``): a :class:`VNStdFeature` on ``F`` gives an equivariant frame
   ``z (B, 3, 3)`` and the invariant ``S = F z^T (B, f, 3)`` (``S[c, j] = <F_c, z_j>``);
   ``G = S @ W.T + b`` with a learned ``nn.Linear(3, f)``, so
   ``G[b, c, j] = sum_a S[b, c, a] W[j, a] + b[j]`` (the public code's ``linear0``). ``G`` is
   invariant because ``S`` is; ``G - 1 b^T`` has rank <= 3.

Deviation from the public code, ``self_loop = False``: there every point is its own nearest
neighbour, and its self edge ``[0, x_i]`` gives block 1 rank-1 features (all channels
parallel to ``x_i``). Where a channel's coefficient is nearly 0, the VN batch norm
(``x * BN(|x|) / |x|``) scales a vector of rounding noise to unit size. Measured in float32
(tiny models, 30 random 64-point clouds, rotated vs not, error relative to the largest
output): with the self edge 7 of 30 above 1e-4 (worst 2.7e-2); without it 0 of 30 (worst
5e-5). Over 100 48-point clouds without it, 3 exceed 1e-4, one because the dynamic graph
swapped a near-tied neighbour (worst 4e-2; static graph: 2 of 100, worst 3.5e-4).
``self_loop = True`` restores the public graph (same cost).

Deviation from the public code, ``batch_statistics = False`` (``model.encoder_batch_statistics``,
the project's default): the batch norms keep their initial statistics (mean 0, variance 1) in
training too, so each is an affine map of its channel's norms and a cloud's features never
depend on the other clouds of its batch. With batch statistics at the warm-up's batch of 8, the
overfit ladder's rungs of 32 to 65 steps learn no rotation in 600 steps; with fixed ones they
do (``docs/results/ladder-tiny.md``). Unnormalized features are small at initialization (they
shrink through the layers); rotations are read from their directions.

The correlation of a pair is :func:`correlation`: ``C = G_fixed @ F_moving`` (``(B, f, 3)``),
which rotates with the moving cloud and ignores the fixed cloud's rotation.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, NamedTuple

import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator
from torch import nn

from assemlm.model.pretrained import load_config, load_weights, save_pretrained
from assemlm.model.vn import (
    VNBatchNorm,
    VNLinearLeakyReLU,
    VNStdFeature,
    gather_add_centre,
    graph_features,
    knn,
    vn_mean_pool,
)

__all__ = [
    "ENCODERS",
    "DGCNNEncoder",
    "EncoderConfig",
    "EncoderOutput",
    "VNDGCNNEncoder",
    "build_encoder",
    "centre",
    "correlation",
    "encode_pair",
    "encode_pair_points",
    "encoder_from_pretrained",
    "save_encoder",
]


# ----------------------------------------------------------------------------- config
class EncoderConfig(BaseModel):
    """Settings of a point encoder. ``from_params`` reads ``params.model``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["vn_dgcnn", "dgcnn"] = Field(default="vn_dgcnn", description="A key of ENCODERS.")
    width: int = Field(default=64, ge=8, le=4096, description="f: F is (f, 3), G (f, f) (paper: 1024).")
    knn: int = Field(
        default=10, ge=1, le=128, description="k neighbours per point, itself not counted unless self_loop (paper: 20)."
    )
    channels: int = Field(
        default=21, ge=1, le=1024,
        description="Hidden width of the graph layers: VN channels (3-vectors) for vn_dgcnn "
        "(public code: 64 // 3 = 21), scalar channels for dgcnn (keeps the parameter counts close).",
    )  # fmt: skip
    block_layers: tuple[int, ...] = Field(
        default=(2, 2, 1), min_length=1, description="Edge layers per graph block (public code: 2, 2, 1)."
    )
    graph: Literal["dynamic", "static"] = Field(
        default="dynamic",
        description="dynamic: kNN on the current features in every block (DGCNN); "
        "static: the coordinate graph for all blocks.",
    )
    self_loop: bool = Field(
        default=False,
        description="Count each point among its own k neighbours (the public code does). Off by "
        "default: the self edge [0, x_i] makes rank-1 features whose near-zero vectors the VN "
        "batch norm blows up to unit size, so float32 rounding breaks equivariance by up to 1e-2.",
    )
    negative_slope: float = Field(default=0.2, ge=0, lt=1)
    concat_global_mean: bool = Field(
        default=False, description="Public-code layout: point layer to f/2, concat its mean, pool."
    )
    normalize_frame: bool = Field(default=False, description="Orthonormalize the std-feature frame.")
    batch_statistics: bool = Field(
        default=True,
        description="Batch norms normalize by the batch's statistics in training (the public code). "
        "False: always by their initial statistics (mean 0, variance 1), an affine map of each "
        "channel's norms, so a cloud's features never depend on the other clouds of its batch.",
    )

    @model_validator(mode="after")
    def _check(self) -> EncoderConfig:
        if any(n < 1 for n in self.block_layers):
            raise ValueError(f"block_layers must all be >= 1, got {self.block_layers}")
        if self.concat_global_mean and self.width % 2:
            raise ValueError(f"concat_global_mean needs an even width, got {self.width}")
        return self

    @classmethod
    def from_params(cls, params: Any, **overrides: Any) -> EncoderConfig:
        """From a :class:`assemlm.config.Params` (or anything with ``.model`` holding
        ``encoder``, ``encoder_width``, ``encoder_channels`` and ``knn``); ``overrides`` set
        further fields."""
        model = params.model
        return cls(
            kind=model.encoder,
            width=model.encoder_width,
            channels=model.encoder_channels,
            knn=model.knn,
            batch_statistics=model.encoder_batch_statistics,
            **overrides,
        )


class EncoderOutput(NamedTuple):
    """``F``: ``(B, f, 3)`` equivariant features (rows are 3-vectors, like points);
    ``G``: ``(B, f, f)`` invariant features."""

    F: torch.Tensor
    G: torch.Tensor


def centre(points: torch.Tensor) -> torch.Tensor:
    """``points (B, N, 3)`` minus each cloud's mean."""
    return points - points.mean(dim=1, keepdim=True)


def correlation(G_fixed: torch.Tensor, F_moving: torch.Tensor) -> torch.Tensor:
    """``C = G_fixed @ F_moving``: ``(B, f, f) @ (B, f, 3) -> (B, f, 3)`` (a matrix product,
    DESIGN 5). Rotating the moving cloud by ``R`` gives ``C @ R.T``; rotating the fixed cloud
    leaves ``C`` unchanged (VN-DGCNN)."""
    return torch.matmul(G_fixed, F_moving)


def encode_pair(encoder: nn.Module, fixed: torch.Tensor, moving: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """``F_f, G_f, F_m, G_m`` of a batch of (fixed, moving) clouds. Clouds of the same size go
    through the encoder as one batch: in training mode its batch norms then see one set of
    statistics, the blend their running averages hold at evaluation (two calls would
    normalize fixed and moving clouds by different statistics in training only)."""
    return _encode_pair(encoder, fixed, moving)


def encode_pair_points(encoder: nn.Module, fixed: torch.Tensor, moving: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """As :func:`encode_pair`, with the per-point features of ``encoder.encode_points``:
    ``F_f, G_f, V_f, F_m, G_m, V_m`` (one encoder pass)."""
    return _encode_pair(lambda points: _flat(*encoder.encode_points(points)), fixed, moving)


def _flat(output: EncoderOutput, V: torch.Tensor) -> tuple[torch.Tensor, ...]:
    return (*output, V)


def _encode_pair(
    encode: Callable[[torch.Tensor], tuple[torch.Tensor, ...]], fixed: torch.Tensor, moving: torch.Tensor
) -> tuple[torch.Tensor, ...]:
    if fixed.shape[1:] == moving.shape[1:]:
        b = len(fixed)
        outputs = encode(torch.cat([fixed, moving]))
        return (*(x[:b] for x in outputs), *(x[b:] for x in outputs))
    return (*encode(fixed), *encode(moving))


def _check_points(points: torch.Tensor, config: EncoderConfig) -> None:
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B, N, 3), got {tuple(points.shape)}")
    need = config.knn + (0 if config.self_loop else 1)
    if points.shape[1] < need:
        raise ValueError(f"clouds need at least {need} points (k = {config.knn}), got N = {points.shape[1]}")


# ----------------------------------------------------------------------------- shared parts
class _Encoder(nn.Module):
    """Both encoders: ``config``, and ``train()`` that leaves the batch norms in evaluation
    mode (their fixed statistics) unless ``config.batch_statistics``."""

    config: EncoderConfig

    def train(self, mode: bool = True) -> _Encoder:
        super().train(mode)
        if not self.config.batch_statistics:
            for module in self.modules():
                if isinstance(module, (VNBatchNorm, nn.modules.batchnorm._BatchNorm)):
                    module.train(False)
        return self


class _Head(nn.Module):
    """``F (B, f, 3) -> G (B, f, f)``: VN standard feature, then ``nn.Linear(3, f)``."""

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.std_feature = VNStdFeature(config.width, config.negative_slope, config.normalize_frame)
        self.to_g = nn.Linear(3, config.width)

    def forward(self, F: torch.Tensor, plain: bool = False) -> torch.Tensor:
        # F is (B, f, 3): channels then coordinates, already the VN layout (no spatial dims).
        std, _ = self.std_feature(F, plain=plain)
        return self.to_g(std)


# ----------------------------------------------------------------------------- VN-DGCNN
def _graph_blocks(
    config: EncoderConfig, first_channels: int, layer: Callable[[int, int, float], nn.Module]
) -> nn.ModuleList:
    """The edge-convolution blocks: per block, a layer on the ``2 c_in`` edge features
    ``[x_j - x_i, x_i]`` (``c_in = first_channels`` in the first block) and
    ``block_layers[b] - 1`` more of width ``config.channels``."""
    c, slope = config.channels, config.negative_slope
    blocks = nn.ModuleList()
    for b, n_layers in enumerate(config.block_layers):
        c_in = first_channels if b == 0 else c
        layers = [layer(2 * c_in, c, slope)] + [layer(c, c, slope) for _ in range(n_layers - 1)]
        blocks.append(nn.ModuleList(layers))
    return blocks


class VNDGCNNEncoder(_Encoder):
    """Vector Neuron DGCNN: ``points (B, N, 3) -> EncoderOutput(F (B, f, 3), G (B, f, f))``.

    See the module docstring for the architecture. Runs on the input's device and dtype
    (move the module with ``.to``); clouds need ``N > k`` points (``N >= k`` with ``self_loop``).
    """

    def __init__(self, config: EncoderConfig | None = None) -> None:
        super().__init__()
        config = config or EncoderConfig()
        self.config = config
        c, slope = config.channels, config.negative_slope
        self.blocks = _graph_blocks(config, 1, VNLinearLeakyReLU)
        point_out = config.width // 2 if config.concat_global_mean else config.width
        self.point_layer = VNLinearLeakyReLU(c * len(config.block_layers), point_out, slope, share_nonlinearity=True)
        self.head = _Head(config)

    def _pool_points(self, x: torch.Tensor, plain: bool = False) -> torch.Tensor:
        if plain:
            F = vn_mean_pool(self.point_layer.forward_plain(x))
        else:
            F = self.point_layer(x, pool=True)  # (B, f', 3), the per-point output never built
        if self.config.concat_global_mean:
            # [x, mean(x) broadcast] pooled over the points is [mean(x), mean(x)].
            F = torch.cat([F, F], dim=1)
        return F

    def forward(self, points: torch.Tensor) -> EncoderOutput:
        return self.encode_points(points)[0]

    def encode_points(self, points: torch.Tensor) -> tuple[EncoderOutput, torch.Tensor]:
        """``forward``'s output and the per-point features it pools: the graph blocks'
        outputs ``V (B, C L, 3, N)`` (``C = channels``, ``L`` blocks), equivariant like ``F``
        (``V(P @ R.T + t) = R V(P)`` on the 3-axis)."""
        k = self.config.knn
        _check_points(points, self.config)
        x = centre(points).transpose(1, 2).unsqueeze(1)  # (B, 1, 3, N)
        idx = None
        outs = []
        for block in self.blocks:
            if idx is None or self.config.graph == "dynamic":
                idx = knn(x, k, self.config.self_loop)
            # Edge tensors (B, c, 3, N, k); the block's last layer pools over k: (B, c, 3, N).
            last = len(block) - 1
            x = block[0].forward_graph(x, idx, pool=last == 0)
            for i in range(1, last + 1):
                x = block[i](x, pool=i == last)
            outs.append(x)
        V = torch.cat(outs, dim=1)
        F = self._pool_points(V)
        return EncoderOutput(F, self.head(F)), V

    def forward_unfused(self, points: torch.Tensor) -> EncoderOutput:
        """The same function written as the public code does it: the edge features
        ``[x_j - x_i, x_i]`` ``(B, 2 C, 3, N, k)`` are materialized and go through each
        layer's plain forward. For tests (equal to :meth:`forward` to float rounding) and as
        the benchmark's local baseline."""
        k = self.config.knn
        _check_points(points, self.config)
        x = centre(points).transpose(1, 2).unsqueeze(1)
        idx = None
        outs = []
        for block in self.blocks:
            if idx is None or self.config.graph == "dynamic":
                idx = knn(x, k, self.config.self_loop)
            h = graph_features(x, idx)
            for layer in block:
                h = layer.forward_plain(h)
            x = vn_mean_pool(h)
            outs.append(x)
        F = self._pool_points(torch.cat(outs, dim=1), plain=True)
        return EncoderOutput(F, self.head(F, plain=True))


# ----------------------------------------------------------------------------- DGCNN
class _EdgeLinearBNLeaky(nn.Module):
    """Scalar counterpart of :class:`VNLinearLeakyReLU`: linear (no bias) -> batch norm ->
    leaky-ReLU over the channel dim of ``(B, C_in, *S)``; :meth:`forward_graph` uses the
    same split of ``W [x_j - x_i; x_i]`` as the VN layer."""

    def __init__(self, in_channels: int, out_channels: int, negative_slope: float) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.linear = nn.Linear(in_channels, out_channels, bias=False)
        self.bn = nn.BatchNorm1d(out_channels)
        self.act = nn.LeakyReLU(negative_slope)

    def _activate(self, y: torch.Tensor) -> torch.Tensor:
        b, c = y.shape[:2]
        return self.act(self.bn(y.reshape(b, c, -1))).view(y.shape)

    def _matmul(self, weight: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        b, c = x.shape[:2]
        return torch.bmm(weight.expand(b, -1, -1), x.reshape(b, c, -1)).view(b, weight.shape[0], *x.shape[2:])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._activate(self._matmul(self.linear.weight, x))

    def forward_graph(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """``x (B, C, N)``, ``idx (B, N, k)`` -> ``(B, C_out, N, k)``, equal to
        ``self(graph_features(x, idx))``."""
        c = x.shape[1]
        w1, w2 = self.linear.weight[:, :c], self.linear.weight[:, c:]
        neighbour, centre_ = self._matmul(torch.cat([w1, w2 - w1], dim=0), x).chunk(2, dim=1)
        return self._activate(gather_add_centre(neighbour, centre_, idx))


class DGCNNEncoder(_Encoder):
    """Plain (scalar) DGCNN behind the same head: the "w/o equivariant" ablation.

    Same graph blocks as :class:`VNDGCNNEncoder` with ``channels`` scalar channels (input:
    the 3 centred coordinates), a point layer to ``3 f`` channels read as ``f`` 3-vectors,
    the mean over points (``F (B, f, 3)``), and the same head (``G (B, f, f)``). Centred
    like VN-DGCNN (so translation invariant) but not rotation equivariant.
    """

    def __init__(self, config: EncoderConfig | None = None) -> None:
        super().__init__()
        config = config or EncoderConfig(kind="dgcnn")
        self.config = config
        c, slope = config.channels, config.negative_slope
        self.blocks = _graph_blocks(config, 3, _EdgeLinearBNLeaky)
        point_out = config.width // 2 if config.concat_global_mean else config.width
        self.point_layer = _EdgeLinearBNLeaky(c * len(config.block_layers), 3 * point_out, slope)
        self.head = _Head(config)

    def _features(self, points: torch.Tensor, unfused: bool) -> tuple[EncoderOutput, torch.Tensor]:
        k = self.config.knn
        _check_points(points, self.config)
        x = centre(points).transpose(1, 2)  # (B, 3, N)
        idx = None
        outs = []
        for block in self.blocks:
            if idx is None or self.config.graph == "dynamic":
                idx = knn(x, k, self.config.self_loop)
            if unfused:
                h = graph_features(x, idx)
                for layer in block:
                    h = layer(h)
            else:
                h = block[0].forward_graph(x, idx)
                for layer in block[1:]:
                    h = layer(h)
            x = h.mean(dim=-1)  # (B, c, N)
            outs.append(x)
        V = torch.cat(outs, dim=1)
        y = self.point_layer(V)  # (B, 3 f', N)
        F = y.mean(dim=-1).view(y.shape[0], -1, 3)  # (B, f', 3)
        if self.config.concat_global_mean:
            F = torch.cat([F, F], dim=1)
        return EncoderOutput(F, self.head(F)), V

    def forward(self, points: torch.Tensor) -> EncoderOutput:
        return self._features(points, unfused=False)[0]

    def encode_points(self, points: torch.Tensor) -> tuple[EncoderOutput, torch.Tensor]:
        """``forward``'s output and the per-point features it pools: the graph blocks'
        outputs ``V (B, C L, N)`` (scalar channels; not equivariant)."""
        return self._features(points, unfused=False)

    def forward_unfused(self, points: torch.Tensor) -> EncoderOutput:
        """As :meth:`VNDGCNNEncoder.forward_unfused`: edge features materialized."""
        return self._features(points, unfused=True)[0]


# ----------------------------------------------------------------------------- registry
#: Encoder classes by ``EncoderConfig.kind`` (= ``params.model.encoder``).
ENCODERS: dict[str, Callable[[EncoderConfig], nn.Module]] = {
    "vn_dgcnn": VNDGCNNEncoder,
    "dgcnn": DGCNNEncoder,
}


def build_encoder(config: EncoderConfig | Any) -> nn.Module:
    """The encoder ``config.kind`` names; ``config`` may also be a ``Params`` (read through
    :meth:`EncoderConfig.from_params`)."""
    if not isinstance(config, EncoderConfig):
        config = EncoderConfig.from_params(config)
    return ENCODERS[config.kind](config)


def save_encoder(encoder: nn.Module, directory: str | Path) -> Path:
    """The encoder alone as a ``save_pretrained`` directory (what SFT loads)."""
    return save_pretrained(encoder, encoder.config, directory)


def encoder_from_pretrained(directory: str | Path, map_location: str | torch.device = "cpu") -> nn.Module:
    """An encoder saved by :func:`save_encoder` (or a warm-up run's ``encoder/``)."""
    config = load_config(EncoderConfig, directory, "point-encoder")
    return load_weights(build_encoder(config), directory, map_location)
