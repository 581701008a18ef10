"""Vector Neuron layers (Deng et al. 2021) and k-nearest-neighbour graph features.

Layout: a VN feature tensor is ``(B, C, 3, *S)``: batch, channels, the 3 coordinates of each
channel's vector, then spatial dims (``N`` points, or ``N, k`` edges). A rotation ``R`` acts
on the coordinate axis: with DESIGN 3's row convention a cloud ``P (B, N, 3)`` becomes
``P @ R.T``, i.e. every vector ``v`` becomes ``R v``; in this layout
``x' = einsum('ij,bcj...->bci...', R, x)``. Every layer here commutes with that action
exactly (up to float rounding): it mixes channels only through linear maps shared by the 3
coordinates, and every nonlinearity depends on the vectors only through inner products and
norms.

The layers take any number of spatial dims (``*S`` may be empty: pooled features
``(B, C, 3)``). Nothing here names a device: every tensor is created from its input.

Speed (CPU): VN-DGCNN's cost is memory traffic over edge tensors ``(B, C, 3, N, k)``, not
matmuls. So: the first layer of each graph block runs its matmul on the ``N`` points and
gathers the result (:meth:`VNLinearLeakyReLU.forward_graph`); batch norm and leaky-ReLU are
one autograd node with a closed-form backward that keeps almost nothing
(:func:`vn_batchnorm_leaky_relu`); inner products over the 3 coordinates are three
multiply-adds (torch's ``sum``/``vector_norm`` over that short strided dim are 5-15x
slower); channel matmuls are ``bmm`` with the weight broadcast (``matmul`` would transpose
copies). The plain formulation is kept (``forward_plain``, :func:`graph_features`) and the
tests pin that both compute the same function and gradients.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from assemlm.geometry.rotations import gram_schmidt

#: Added to vector norms (as in the public VN code) so a zero vector gives no 0 / 0.
VN_EPS = 1e-6
#: Whether the fused VN batch-norm + leaky-ReLU keeps its five scalar fields for backward
#: (faster backward) or recomputes them from its input (less memory).
SAVE_FIELDS = False

__all__ = [
    "VN_EPS",
    "VNBatchNorm",
    "VNLeakyReLU",
    "VNLinear",
    "VNLinearLeakyReLU",
    "VNStdFeature",
    "gather_add_centre",
    "gather_neighbours",
    "graph_features",
    "knn",
    "vn_batchnorm_leaky_relu",
    "vn_leaky_relu",
    "vn_mean_pool",
]


# ----------------------------------------------------------------------------- functional
def _channel_matmul(weight: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``weight (C_out, C_in)`` applied over the channel dim of ``x (B, C_in, *rest)``.

    One batched matmul over the flattened ``3 * prod(S)`` trailing elements: the same map for
    every coordinate, so it commutes with rotations."""
    b, c = x.shape[:2]
    # bmm with the weight broadcast over the batch: torch.matmul(2-D, 3-D) folds the batch
    # into a transposed copy of x and returns a channels-last (non-contiguous) result.
    out = torch.bmm(weight.expand(b, -1, -1), x.reshape(b, c, -1))
    return out.view(b, weight.shape[0], *x.shape[2:])


def _dot3(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Inner product over the coordinate dim 2, dropped: ``(B, C, 3, *S) -> (B, C, *S)``
    (broadcasts over channels). Written as three multiply-adds of coordinate slices: torch's
    reductions over a short strided dim (``sum(dim=2)``, ``vector_norm(dim=2)``) are several
    times slower on CPU."""
    out = a[:, :, 0] * b[:, :, 0]
    out.addcmul_(a[:, :, 1], b[:, :, 1]).addcmul_(a[:, :, 2], b[:, :, 2])
    return out


def _vec_dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Inner product over the coordinate dim 2, kept: ``(B, C, 3, *S) -> (B, C, 1, *S)``."""
    return _dot3(a, b).unsqueeze(2)


def _vec_norm(x: torch.Tensor) -> torch.Tensor:
    """``|x|`` over the coordinate dim 2, dropped: ``(B, C, 3, *S) -> (B, C, *S)``."""
    return _dot3(x, x).sqrt()


def vn_leaky_relu(p: torch.Tensor, d: torch.Tensor, negative_slope: float = 0.2) -> torch.Tensor:
    """VN leaky-ReLU of features ``p`` along learned directions ``d`` (both ``(B, C, 3, *S)``;
    ``d`` may have ``C = 1``, shared by all channels).

    Where ``<p, d> >= 0`` the vector is kept; otherwise its component along ``d`` is removed,
    and the result is blended as ``slope * p + (1 - slope) * that``:
    ``out = p - (1 - slope) * min(<p, d>, 0) / (|d|^2 + eps) * d``.
    """
    dot = _vec_dot(p, d)
    dd = _vec_dot(d, d)
    coef = dot.clamp(max=0) * (1.0 - negative_slope) / (dd + VN_EPS)
    return p - coef * d


def _expand_channels(v: torch.Tensor, spatial: int) -> torch.Tensor:
    """Per-channel ``(C,)`` -> ``(1, C, 1, ..)`` against ``(B, C, *S)`` with ``spatial`` dims."""
    return v.view(1, -1, *([1] * spatial))


def _pooled_product(v: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``(v * w[:, :, None]).mean(-1)`` for ``v (B, C, 3, M)``, ``w (B, C, M)`` without the
    product tensor: one small matmul per batch element (``v[b]`` is contiguous even when
    ``v`` is a channel slice, so nothing is copied)."""
    m = v.shape[-1]
    if v.shape[0] == 0:
        return v.new_zeros(v.shape[:3])
    outs = [torch.matmul(v[b], w[b].unsqueeze(-1)).squeeze(-1) for b in range(v.shape[0])]
    return torch.stack(outs).div_(m)


class _VNBatchNormLeakyReLU(torch.autograd.Function):
    """VN batch norm then VN leaky-ReLU in one autograd node (the hot path of VN-DGCNN).

    Same function as ``vn_leaky_relu(bn(p), d)`` with ``pd = [p; d]`` stacked on the channel
    dim (``d`` with ``C_d = C_p`` or ``1`` channels). Plain autograd keeps about ten
    edge-sized intermediates per layer alive and runs about twice as many passes over them;
    this node keeps only its input (for a graph layer not even that: the per-point tensors
    it is gathered from), recomputes the scalar fields per vector (``|p|``, the scale,
    ``<p, d>``, ``|d|^2``, the leaky coefficient; kept instead with :data:`SAVE_FIELDS`) and
    computes the gradient in closed form:

    with ``r = |p| + eps``, ``s = BN(r) / r``, ``t = s <p, d>``, ``c = (1 - a) min(t, 0) /
    (|d|^2 + eps)``, ``out = s p - c d`` and upstream ``g``:
    ``tau = dL/dt = -(1 - a) [t < 0] <g, d> / (|d|^2 + eps)``, ``dL/ds = <g, p> + tau <p, d>``,
    ``dL/dp = s g + tau s d + (dL/dr) p / |p|`` (``dL/dr`` through ``s`` and the batch
    norm, including its batch statistics in train mode) and
    ``dL/dd = -c g + tau s p + 2 <g, d> c / (|d|^2 + eps) d``.

    With ``pool`` the output is the mean over the last dim, computed without building the
    unpooled tensor (its gradient is a broadcast, never materialized either).
    """

    @staticmethod
    def _fields(p, d, weight, bias, mean, invstd, slope, pnorm=None):
        """The scalar fields ``(B, C, *S)`` of the layer: ``|p|``, ``s``, ``<p, d>``,
        ``|d|^2 + eps``, ``c``."""
        spatial = p.dim() - 3
        pnorm = _vec_norm(p) if pnorm is None else pnorm
        r = pnorm + VN_EPS
        scale = (r - _expand_channels(mean, spatial)).mul_(_expand_channels(invstd * weight, spatial))
        scale.add_(_expand_channels(bias, spatial)).div_(r)
        pdot = _dot3(p, d)
        dsq = _dot3(d, d).add_(VN_EPS)
        coef = (scale * pdot).clamp_(max=0).mul_(1.0 - slope).div_(dsq)
        return pnorm, scale, pdot, dsq, coef

    @staticmethod
    def forward(ctx, pd, centre, idx, weight, bias, bn, n_out, slope, pool, save_fields):  # type: ignore[override]
        # With ``centre`` and ``idx`` given, ``pd`` is the per-point ``neighbour`` tensor and
        # the edge input is ``_gather_add(pd, centre, idx)``; backward rebuilds it instead of
        # keeping it (k times smaller to keep).
        graph = centre is not None
        if graph:
            ctx.point_shape = pd.shape
            points = (pd, centre, idx)
            pd = _gather_add(pd, centre, idx)
        p, d = pd[:, :n_out], pd[:, n_out:]
        spatial = pd.dim() - 3
        pnorm = _vec_norm(p)
        mean, invstd = bn.stats(pnorm + VN_EPS if bn.training else None)
        pnorm, scale, pdot, dsq, coef = _VNBatchNormLeakyReLU._fields(p, d, weight, bias, mean, invstd, slope, pnorm)
        if pool and spatial == 1:
            out = _pooled_product(p, scale)  # mean_m s p
            if d.shape[1] == 1:  # mean_m c d, d shared by the channels: one matmul
                out -= torch.matmul(coef, d[:, 0].transpose(1, 2)) / p.shape[-1]
            else:
                out -= _pooled_product(d, coef)
        else:
            # A graph layer's edge input is its own buffer (rebuilt in backward): write the
            # output over its p half instead of allocating another edge-sized tensor.
            out = p.mul_(scale.unsqueeze(2)) if graph else p * scale.unsqueeze(2)
            out.addcmul_(d, coef.unsqueeze(2), value=-1.0)
            if pool:
                out = out.mean(dim=-1)
        fields = (pnorm, scale, pdot, dsq, coef) if save_fields else ()
        ctx.save_for_backward(*(points if graph else (pd,)), weight, bias, mean, invstd, *fields)
        ctx.n_out, ctx.slope, ctx.pool, ctx.training, ctx.graph = n_out, slope, pool, bn.training, graph
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):  # type: ignore[override]
        # Scalar fields are (B, C, *S); temporaries are updated in place and dropped early,
        # so at most about eight of them are alive at once.
        saved = ctx.saved_tensors
        if ctx.graph:
            idx = saved[2]
            pd = _gather_add(*saved[:3])
            saved = saved[3:]
        else:
            pd, saved = saved[0], saved[1:]
        weight, bias, mean, invstd, *fields = saved
        n_out, slope, pool = ctx.n_out, ctx.slope, ctx.pool
        p, d = pd[:, :n_out], pd[:, n_out:]
        spatial = pd.dim() - 3
        shared = d.shape[1] == 1
        if not fields:  # recomputed: a few passes over pd instead of keeping 5 fields per vector
            fields = _VNBatchNormLeakyReLU._fields(p, d, weight, bias, mean, invstd, slope)
        pnorm, scale, pdot, dsq, coef = fields
        del fields
        g_pooled = None
        if pool:
            m = p.shape[-1]
            g_pooled = grad / m  # (B, C, 3, *S[:-1])
            grad = g_pooled.unsqueeze(-1).expand(p.shape)  # a broadcast, never materialized
        if pool and shared and spatial == 1:
            gd = torch.matmul(g_pooled, d[:, 0])  # <g, d>: (B, C, 3) @ (B, 3, M)
        else:
            gd = _dot3(grad, d)
        gp = _dot3(grad, p)
        dd_coef = (gd * coef).mul_(2.0).div_(dsq)  # dL/d(|d|^2) * 2 = 2 <g, d> c / (|d|^2 + eps)
        tau = gd.masked_fill_(coef >= 0, 0.0).mul_(-(1.0 - slope)).div_(dsq)  # dL/dt
        del gd, dsq
        gscale = gp.addcmul_(tau, pdot)  # dL/ds
        del gp, pdot
        r = pnorm + VN_EPS
        gr = gscale / r  # dL/dBN(r), turned into dL/dr in place below
        xhat = (r - _expand_channels(mean, spatial)).mul_(_expand_channels(invstd, spatial))
        dims = [0, *range(2, r.dim())]
        sum_g = gr.sum(dim=dims)
        sum_gx = (gr * xhat).sum(dim=dims)
        grad_bias = sum_g if ctx.needs_input_grad[4] else None
        grad_weight = sum_gx if ctx.needs_input_grad[3] else None
        if ctx.training:  # through the batch statistics too
            count = gr.numel() // gr.shape[1]
            gr.sub_(_expand_channels(sum_g / count, spatial))
            gr.addcmul_(xhat, _expand_channels(sum_gx / count, spatial), value=-1.0)
        del xhat
        gr.mul_(_expand_channels(weight * invstd, spatial))
        gr.sub_(gscale.mul_(scale).div_(r))  # through 1 / r in s = BN(r) / r
        del gscale, r
        radial = gr.div_(pnorm).masked_fill_(pnorm == 0, 0.0)  # dL/dp radial part = radial * p
        del gr, pnorm
        ts = tau.mul_(scale)  # dL/d<p, d>
        del tau
        grad_pd = torch.empty_like(pd)
        gp_out, gd_out = grad_pd[:, :n_out], grad_pd[:, n_out:]
        torch.mul(grad, scale.unsqueeze(2), out=gp_out)
        gp_out.addcmul_(d, ts.unsqueeze(2)).addcmul_(p, radial.unsqueeze(2))
        del radial, scale
        # dL/dd = -c g + ts p + dd_coef d, summed over the channels when d is shared.
        if not shared:
            torch.mul(p, ts.unsqueeze(2), out=gd_out)
            gd_out.addcmul_(grad, coef.unsqueeze(2), value=-1.0).addcmul_(d, dd_coef.unsqueeze(2))
        else:
            for a in range(3):
                torch.sum(p[:, :, a] * ts, dim=1, out=gd_out[:, 0, a])
            if pool and spatial == 1:  # sum_c g[c, a] c[c, m] = (g^T @ c)[a, m]
                gd_out[:, 0].sub_(torch.matmul(g_pooled.transpose(1, 2), coef))
            else:
                gd_out.sub_((grad * coef.unsqueeze(2)).sum(dim=1, keepdim=True))
            gd_out.addcmul_(d, dd_coef.sum(dim=1, keepdim=True).unsqueeze(2))
        del pd, p, d
        grad_centre = None
        if ctx.graph:
            need = ctx.needs_input_grad[:2]
            grad_pd, grad_centre = _gather_add_backward(grad_pd, idx, ctx.point_shape, need)
        return grad_pd, grad_centre, None, grad_weight, grad_bias, None, None, None, None, None


def vn_batchnorm_leaky_relu(
    pd: torch.Tensor,
    n_out: int,
    bn: VNBatchNorm,
    negative_slope: float = 0.2,
    pool: bool = False,
    graph: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """``vn_leaky_relu(bn(p), d)`` for ``pd = [p; d]`` (``(B, n_out + C_d, 3, *S)``, ``C_d``
    = ``n_out`` or 1), fused (see :class:`_VNBatchNormLeakyReLU`); with ``pool`` the mean over
    the last dim of the result, ``(B, n_out, 3, *S[:-1])``.

    With ``graph = (centre, idx)`` the input is ``gather_add_centre(pd, centre, idx)``
    (``pd``, ``centre`` ``(B, C, 3, N)``, ``idx (B, N, k)``), built inside and rebuilt in
    backward rather than kept."""
    centre, idx = graph if graph is not None else (None, None)
    return _VNBatchNormLeakyReLU.apply(
        pd, centre, idx, bn.weight, bn.bias, bn, n_out, negative_slope, pool, SAVE_FIELDS
    )


def vn_mean_pool(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Mean over a spatial dim (``-1``: the last; neighbours or points). Equivariant."""
    return x.mean(dim=dim)


# ----------------------------------------------------------------------------- layers
class VNLinear(nn.Module):
    """Channel mixing ``(B, C_in, 3, *S) -> (B, C_out, 3, *S)``, no bias (a bias would break
    equivariance). ``weight``: ``(C_out, C_in)``, initialized like ``nn.Linear``."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _channel_matmul(self.weight, x)

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}"


class VNBatchNorm(nn.Module):
    """Batch norm of vector norms: ``x * BN(|x| + eps) / (|x| + eps)`` per channel.

    ``x``: ``(B, C, 3, *S)``. The norms ``(B, C, *S)`` go through an ordinary batch norm
    (statistics over the batch and spatial dims, running averages for eval). Norms are
    rotation invariant, so the scale is too and the layer is equivariant, in train mode as
    well (even with a different rotation per cloud of the batch). In train mode torch's
    batch norm needs more than one value per channel (``B * prod(S) > 1``).
    """

    def __init__(self, num_features: int, eps: float = 1e-5, momentum: float = 0.1) -> None:
        super().__init__()
        self.num_features, self.eps, self.momentum = num_features, eps, momentum
        self.weight = nn.Parameter(torch.ones(num_features))
        self.bias = nn.Parameter(torch.zeros(num_features))
        self.register_buffer("running_mean", torch.zeros(num_features))
        self.register_buffer("running_var", torch.ones(num_features))
        self.register_buffer("num_batches_tracked", torch.tensor(0, dtype=torch.long))

    @torch.no_grad()
    def stats(self, norm: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, invstd)`` per channel that :meth:`norm_scale` normalizes ``norm
        (B, C, *S)`` with: batch statistics in train mode (updating the running averages as
        ``F.batch_norm`` does: biased variance to normalize, unbiased in the running average;
        ``momentum=None`` is the cumulative average), running ones in eval mode."""
        if not self.training or norm is None:
            return self.running_mean, (self.running_var + self.eps).rsqrt()
        dims = [0, *range(2, norm.dim())]
        count = norm.numel() // norm.shape[1]
        if count <= 1:
            raise ValueError(
                f"Expected more than 1 value per channel when training, got input size {tuple(norm.shape)}"
            )
        var, mean = torch.var_mean(norm, dim=dims, correction=0)
        self.num_batches_tracked.add_(1)
        factor = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
        self.running_mean.lerp_(mean, factor)
        self.running_var.lerp_(var * (count / (count - 1)), factor)
        return mean, (var + self.eps).rsqrt()

    def norm_scale(self, norm: torch.Tensor) -> torch.Tensor:
        """``BN(norm) / norm`` for norms ``(B, C, *S)`` that already include ``eps`` (plain
        autograd through ``F.batch_norm``, as ``nn.BatchNorm`` does)."""
        factor = 0.0
        if self.training:
            self.num_batches_tracked.add_(1)
            factor = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
        bn = F.batch_norm(
            norm, self.running_mean, self.running_var, self.weight, self.bias,
            self.training, factor, self.eps,
        )  # fmt: skip
        return bn / norm

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        norm = _vec_norm(x) + VN_EPS
        return x * self.norm_scale(norm).unsqueeze(2)

    def extra_repr(self) -> str:
        return f"{self.num_features}, eps={self.eps}, momentum={self.momentum}"


class VNLeakyReLU(nn.Module):
    """VN leaky-ReLU with a learned direction per channel: ``d = U x`` (``U (C, C)``, or
    ``(1, C)`` with ``share_nonlinearity``), then :func:`vn_leaky_relu`. Shape-preserving."""

    def __init__(self, channels: int, negative_slope: float = 0.2, share_nonlinearity: bool = False) -> None:
        super().__init__()
        self.negative_slope = negative_slope
        self.map_to_dir = VNLinear(channels, 1 if share_nonlinearity else channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return vn_leaky_relu(x, self.map_to_dir(x), self.negative_slope)


class VNLinearLeakyReLU(nn.Module):
    """VN linear -> VN batch norm -> VN leaky-ReLU, the VN-DGCNN building block.

    ``p = BN(W x)``, ``d = U x`` (the direction is read from the layer's input, as in the
    public VN code), ``out = vn_leaky_relu(p, d)``. ``x``: ``(B, C_in, 3, *S)`` ->
    ``(B, C_out, 3, *S)``. ``W`` and ``U`` are stored stacked as one ``(C_out + C_dir, C_in)``
    weight, so both come from a single matmul.

    :meth:`forward_graph` is the same layer applied to the edge features
    ``[x_j - x_i, x_i]`` of a kNN graph without building them (see there).
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        negative_slope: float = 0.2,
        share_nonlinearity: bool = False,
        batch_norm: bool = True,
    ) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.dir_channels = 1 if share_nonlinearity else out_channels
        self.negative_slope = negative_slope
        self.weight = nn.Parameter(torch.empty(out_channels + self.dir_channels, in_channels))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        self.batchnorm = VNBatchNorm(out_channels) if batch_norm else None

    def _activate(
        self, pd: torch.Tensor, pool: bool = False, plain: bool = False, graph: tuple | None = None
    ) -> torch.Tensor:
        if self.batchnorm is not None and not plain:
            return vn_batchnorm_leaky_relu(pd, self.out_channels, self.batchnorm, self.negative_slope, pool, graph)
        if graph is not None:
            pd = gather_add_centre(pd, *graph)
        p, d = pd.split([self.out_channels, self.dir_channels], dim=1)
        if self.batchnorm is not None:
            p = self.batchnorm(p)
        out = vn_leaky_relu(p, d, self.negative_slope)
        return vn_mean_pool(out) if pool else out

    def forward(self, x: torch.Tensor, pool: bool = False) -> torch.Tensor:
        """``(B, C_in, 3, *S) -> (B, C_out, 3, *S)``; with ``pool``, its mean over the last
        dim (``(B, C_out, 3, *S[:-1])``, the unpooled result never built)."""
        return self._activate(_channel_matmul(self.weight, x), pool)

    def forward_plain(self, x: torch.Tensor) -> torch.Tensor:
        """The same function with plain autograd ops (:class:`VNBatchNorm` then
        :func:`vn_leaky_relu`): the reference the fused path is tested against."""
        return self._activate(_channel_matmul(self.weight, x), plain=True)

    def forward_graph(self, x: torch.Tensor, idx: torch.Tensor, pool: bool = False) -> torch.Tensor:
        """The layer on the graph features of ``x`` without materializing them.

        ``x``: ``(B, C, 3, N)`` with ``2 C == in_channels``; ``idx``: ``(B, N, k)`` from
        :func:`knn`. Equal to ``self(graph_features(x, idx))`` (``(B, C_out, 3, N, k)``):
        with ``W = [W1 | W2]`` split by the two halves of the edge feature,
        ``W [x_j - x_i; x_i] = W1 x_j + (W2 - W1) x_i``, so the matmul runs on the ``N``
        points (k times less work) and only its result is gathered over the neighbours.
        With ``pool``: the mean over the ``k`` neighbours, ``(B, C_out, 3, N)``.
        """
        c = x.shape[1]
        if 2 * c != self.in_channels:
            raise ValueError(f"forward_graph needs {self.in_channels // 2} input channels, got {c}")
        w1, w2 = self.weight[:, :c], self.weight[:, c:]
        both = _channel_matmul(torch.cat([w1, w2 - w1], dim=0), x)  # (B, 2 C_pd, 3, N)
        neighbour, centre = both.chunk(2, dim=1)
        return self._activate(neighbour, pool, graph=(centre, idx))

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}, {self.out_channels}, dir_channels={self.dir_channels}, "
            f"negative_slope={self.negative_slope}"
        )


class VNStdFeature(nn.Module):
    """VN standard feature: an equivariant 3 x 3 frame from the features, and the features
    expressed in it (rotation invariant).

    ``x``: ``(B, C, 3, *S)``. Two :class:`VNLinearLeakyReLU` layers (C -> C/2 -> C/4) and a
    :class:`VNLinear` to 3 vectors give the frame ``z (B, 3, 3, *S)`` (``z[:, j]`` is the
    j-th frame vector; it rotates with the input). ``x_std[b, c, j] = <x[b, c], z[b, j]>``,
    ``(B, C, 3, *S)``, is invariant because both factors rotate by the same ``R``. With
    ``normalize_frame`` only two vectors are predicted and Gram-Schmidt (plus their cross
    product) makes the frame a rotation; by default (as in VN-DGCNN's public code) the frame
    is left unnormalized. Returns ``(x_std, z)``.
    """

    def __init__(self, in_channels: int, negative_slope: float = 0.2, normalize_frame: bool = False) -> None:
        super().__init__()
        if in_channels < 4:
            raise ValueError(f"VNStdFeature needs at least 4 channels, got {in_channels}")
        self.normalize_frame = normalize_frame
        self.vn1 = VNLinearLeakyReLU(in_channels, in_channels // 2, negative_slope)
        self.vn2 = VNLinearLeakyReLU(in_channels // 2, in_channels // 4, negative_slope)
        self.vn_frame = VNLinear(in_channels // 4, 2 if normalize_frame else 3)

    def forward(self, x: torch.Tensor, plain: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        if plain:
            z = self.vn_frame(self.vn2.forward_plain(self.vn1.forward_plain(x)))
        else:
            z = self.vn_frame(self.vn2(self.vn1(x)))  # (B, 3 or 2, 3, *S)
        if self.normalize_frame:
            rot = gram_schmidt(z[:, 0].movedim(1, -1), z[:, 1].movedim(1, -1))  # (B, *S, 3, 3) columns
            z = rot.movedim(-1, 1).movedim(-1, 2)  # (B, 3 vectors, 3 coords, *S)
        x_std = torch.einsum("bci...,bji...->bcj...", x, z)
        return x_std, z


# ----------------------------------------------------------------------------- graphs
@torch.no_grad()
def knn(x: torch.Tensor, k: int, include_self: bool = False) -> torch.Tensor:
    """Indices of the ``k`` nearest neighbours of every point.

    ``x``: ``(B, D, N)`` scalar features, or ``(B, C, 3, N)`` VN features (flattened to
    ``D = 3 C``); distance: squared Euclidean over ``D`` (rotation invariant for VN
    features). Returns ``(B, N, k)`` (int64, on ``x``'s device), nearest first. With
    ``include_self`` the point itself is a neighbour (the public DGCNN code's graph, where it
    comes first); by default it is left out (see :class:`~assemlm.model.encoders.EncoderConfig`
    ``self_loop`` for why). Ranks ``2 <x_i, x_j> - |x_j|^2`` (= ``|x_i|^2 - |x_i - x_j|^2``:
    one matmul, no square root). Not differentiable (indices).
    """
    x = x.reshape(x.shape[0], -1, x.shape[-1])
    n = x.shape[-1]
    if not 1 <= k <= (n if include_self else n - 1):
        raise ValueError(f"knn needs 1 <= k <= N{'' if include_self else ' - 1'}, got k={k}, N={n}")
    xt = x.transpose(1, 2)  # (B, N, D)
    score = torch.baddbmm((x * x).sum(dim=1, keepdim=True), xt, x, beta=-1.0, alpha=2.0)  # (B, N, N)
    if not include_self:
        score.diagonal(dim1=1, dim2=2).fill_(-torch.inf)
    return score.topk(k, dim=-1).indices


def gather_neighbours(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x (B, C, *V, N)`` at neighbour indices ``idx (B, N, k)`` -> ``(B, C, *V, N, k)``:
    ``out[..., n, j] = x[..., idx[b, n, j]]``."""
    b, n, k = idx.shape
    flat = x.reshape(b, -1, x.shape[-1])
    out = torch.gather(flat, 2, idx.reshape(b, 1, n * k).expand(-1, flat.shape[1], -1))
    return out.view(*x.shape, k)


def _gather_add(neighbour: torch.Tensor, centre: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``neighbour[..., idx] + centre[..., None]`` built in one buffer (no autograd)."""
    b, n, k = idx.shape
    flat = neighbour.reshape(b, -1, n)
    out = torch.gather(flat, 2, idx.reshape(b, 1, n * k).expand(-1, flat.shape[1], -1))
    out = out.view(*neighbour.shape, k)
    out += centre.unsqueeze(-1)
    return out


def _gather_add_backward(
    grad: torch.Tensor, idx: torch.Tensor, shape: torch.Size, need: tuple[bool, bool]
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """Gradients of :func:`_gather_add` for ``neighbour`` (a scatter-add over the
    neighbour indices) and ``centre`` (the sum over the ``k`` neighbours)."""
    b, n, k = idx.shape
    grad_neighbour = grad_centre = None
    if need[0]:
        flat = grad.reshape(b, -1, n * k)
        index = idx.reshape(b, 1, n * k).expand(-1, flat.shape[1], -1)
        grad_neighbour = grad.new_zeros(b, flat.shape[1], n).scatter_add_(2, index, flat).view(shape)
    if need[1]:
        grad_centre = grad.sum(dim=-1)
    return grad_neighbour, grad_centre


class _GatherAddCentre(torch.autograd.Function):
    """:func:`gather_add_centre`: the add runs in place on the gathered tensor (autograd
    would copy it otherwise, the gather's result being a view)."""

    @staticmethod
    def forward(ctx, neighbour, centre, idx):  # type: ignore[override]
        ctx.save_for_backward(idx)
        ctx.shape = neighbour.shape
        return _gather_add(neighbour, centre, idx)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):  # type: ignore[override]
        (idx,) = ctx.saved_tensors
        return (*_gather_add_backward(grad, idx, ctx.shape, ctx.needs_input_grad[:2]), None)


def gather_add_centre(neighbour: torch.Tensor, centre: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``out[..., n, j] = neighbour[..., idx[b, n, j]] + centre[..., n]`` for ``neighbour``,
    ``centre`` ``(B, C, *V, N)`` and ``idx (B, N, k)``: ``(B, C, *V, N, k)``."""
    return _GatherAddCentre.apply(neighbour, centre, idx)


def graph_features(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Edge features ``[x_j - x_i, x_i]`` of a kNN graph, materialized.

    ``x``: ``(B, C, *V, N)`` (``V = (3,)`` for VN features, empty for scalars); ``idx``:
    ``(B, N, k)``. Returns ``(B, 2 C, *V, N, k)``: the first ``C`` channels are the offsets
    to the neighbours, the last ``C`` the centre point repeated. Equivariant for VN input.
    The encoders avoid building this (see :meth:`VNLinearLeakyReLU.forward_graph`); it is
    the plain formulation they are tested against.
    """
    neighbours = gather_neighbours(x, idx)
    centre = x.unsqueeze(-1).expand_as(neighbours)
    return torch.cat([neighbours - centre, centre], dim=1)
