"""Point encoders: VN layers, VN-DGCNN equivariance/invariance, the DGCNN ablation, the fused
fast path against the plain formulation, config and devices (tiny widths: seconds)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from assemlm.config import Params, load_params
from assemlm.geometry.rotations import random_rotations
from assemlm.model import (
    ENCODERS,
    DGCNNEncoder,
    EncoderConfig,
    EncoderOutput,
    VNDGCNNEncoder,
    build_encoder,
    correlation,
)
from assemlm.model.vn import (
    VNBatchNorm,
    VNLeakyReLU,
    VNLinear,
    VNLinearLeakyReLU,
    VNStdFeature,
    gather_add_centre,
    gather_neighbours,
    graph_features,
    knn,
    vn_mean_pool,
)

TINY = {"width": 16, "knn": 6, "channels": 5}
KINDS = sorted(ENCODERS)


# ----------------------------------------------------------------------------- helpers
def rotations(seed: int, n: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    return torch.from_numpy(random_rotations(np.random.default_rng(seed), n)).to(dtype)


def rotate_rows(X: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """``X (B, M, 3) @ R.T`` with one rotation per batch element (``R (B, 3, 3)``)."""
    return X @ R.transpose(-1, -2)


def rotate_vn(x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """Rotate VN features ``(B, C, 3, *S)`` by ``R (B, 3, 3)``: every vector ``v -> R v``."""
    return torch.einsum("bij,bcj...->bci...", R, x)


def clouds(seed: int, b: int = 3, n: int = 48, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Anisotropic random clouds (no symmetric ones, where mean-pooled vectors would vanish)."""
    g = torch.Generator().manual_seed(seed)
    scale = torch.tensor([1.0, 0.6, 0.3], dtype=torch.float64)
    P = torch.randn(b, n, 3, generator=g, dtype=torch.float64) * scale
    P = P + 0.5 * P.square()  # skewed, so no pooled vector is ~0 by symmetry
    return P.to(dtype)


def bn_modules(module: nn.Module) -> list[nn.Module]:
    return [m for m in module.modules() if isinstance(m, (VNBatchNorm, nn.modules.batchnorm._BatchNorm))]


@torch.no_grad()
def calibrated(encoder: nn.Module, points: torch.Tensor) -> nn.Module:
    """Running batch-norm statistics set from ``points`` (so eval mode is not ~identity and
    the outputs are not ~0), then eval mode."""
    saved = [(m, m.momentum) for m in bn_modules(encoder)]
    for m, _ in saved:
        m.momentum = None  # cumulative average: one batch sets the statistics
    encoder.train()
    encoder(points)
    for m, momentum in saved:
        m.momentum = momentum
    return encoder.eval()


def make(kind: str, dtype: torch.dtype = torch.float64, seed: int = 0, **overrides) -> nn.Module:
    torch.manual_seed(seed)
    return build_encoder(EncoderConfig(kind=kind, **(TINY | overrides))).to(dtype)


def max_rel(actual: torch.Tensor, expected: torch.Tensor) -> float:
    """Max abs difference over the max abs value of ``expected`` (at least 1e-12)."""
    actual, expected = actual.detach(), expected.detach()
    return float((actual - expected).abs().max() / expected.abs().max().clamp_min(1e-12))


def assert_not_trivial(out: EncoderOutput, encoder: nn.Module, F_floor: float = 1e-3, G_floor: float = 1e-4) -> None:
    """Guard the equivariance tests: F must not be ~0 and G must depend on the input (lower
    floors for an encoder on fixed statistics, whose unnormalized features shrink)."""
    assert out.F.abs().max() > F_floor
    assert (out.G - encoder.head.to_g.bias).abs().max() > G_floor


# ----------------------------------------------------------------------------- shapes, config
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(("b", "n", "f", "k"), [(1, 16, 8, 4), (2, 40, 16, 6), (3, 64, 24, 10)])
def test_output_shapes(kind: str, b: int, n: int, f: int, k: int) -> None:
    enc = make(kind, width=f, knn=k).eval()
    out = enc(clouds(0, b, n))
    assert isinstance(out, EncoderOutput)
    assert out.F.shape == (b, f, 3) and out.G.shape == (b, f, f)
    assert out.F.dtype == out.G.dtype == torch.float64
    C = correlation(out.G, out.F)
    assert C.shape == (b, f, 3)


@pytest.mark.parametrize("kind", KINDS)
def test_concat_global_mean_layout(kind: str) -> None:
    enc = calibrated(make(kind, concat_global_mean=True), clouds(1))
    F, G = enc(clouds(2))
    assert F.shape == (3, 16, 3) and G.shape == (3, 16, 16)
    torch.testing.assert_close(F[:, :8], F[:, 8:], rtol=0, atol=0)  # the public layout's halves


def test_config_from_params_and_registry() -> None:
    params = load_params()
    config = EncoderConfig.from_params(params)
    assert (config.kind, config.width, config.channels, config.knn, config.batch_statistics) == (
        params.model.encoder, params.model.encoder_width, params.model.encoder_channels, params.model.knn,
        params.model.encoder_batch_statistics,
    )  # fmt: skip
    assert isinstance(build_encoder(params), ENCODERS[params.model.encoder])
    paper = Params.model_validate(
        {"model": {"encoder": "dgcnn", "encoder_width": 1024, "encoder_channels": 42, "knn": 20}}
    )
    assert EncoderConfig.from_params(paper, graph="static") == EncoderConfig(
        kind="dgcnn", width=1024, channels=42, knn=20, graph="static"
    )
    # every encoder params.yaml may name is registered
    allowed = Params.model_fields["model"].annotation.model_fields["encoder"].annotation.__args__
    assert set(allowed) == set(ENCODERS)
    assert isinstance(build_encoder(EncoderConfig(kind="dgcnn")), DGCNNEncoder)
    assert isinstance(build_encoder(EncoderConfig()), VNDGCNNEncoder)


@pytest.mark.parametrize(
    "bad", [{"width": 4}, {"knn": 0}, {"kind": "pointnet"}, {"block_layers": (2, 0)},
            {"concat_global_mean": True, "width": 17}, {"typo": 1}],
)  # fmt: skip
def test_config_rejects(bad: dict) -> None:
    with pytest.raises(ValueError):
        EncoderConfig(**bad)


@pytest.mark.parametrize("kind", KINDS)
def test_rejects_bad_points(kind: str) -> None:
    enc = make(kind)
    with pytest.raises(ValueError, match="at least 7 points"):
        enc(clouds(0, 2, 6))  # N = 6 < k + 1 = 7 (no self loop)
    enc.config = enc.config.model_copy(update={"self_loop": True})
    enc(clouds(0, 2, 6))
    with pytest.raises(ValueError, match="at least 6 points"):
        enc(clouds(0, 2, 5))
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        enc(torch.zeros(2, 16, 2, dtype=torch.float64))


# ----------------------------------------------------------------------------- VN-DGCNN properties
@pytest.mark.parametrize(("dtype", "tol"), [(torch.float64, 1e-6), (torch.float32, 1e-4)], ids=["float64", "float32"])
@pytest.mark.parametrize(
    "overrides", [{}, {"graph": "static"}, {"normalize_frame": True}, {"concat_global_mean": True}],
    ids=["dynamic", "static", "normalized-frame", "concat-mean"],
)  # fmt: skip
@pytest.mark.parametrize("seed", range(4))
def test_vn_dgcnn_equivariant_F_invariant_G_eval(dtype: torch.dtype, tol: float, overrides: dict, seed: int) -> None:
    P = clouds(3 + seed, dtype=dtype)
    enc = calibrated(make("vn_dgcnn", dtype, seed=seed, **overrides), clouds(100 + seed, dtype=dtype))
    R = rotations(5 + seed, P.shape[0], dtype)  # a different rotation per cloud
    with torch.no_grad():
        out = enc(P)
        rot = enc(rotate_rows(P, R))
    assert_not_trivial(out, enc)
    assert max_rel(rot.F, rotate_rows(out.F, R)) < tol
    assert max_rel(rot.G, out.G) < tol


@pytest.mark.parametrize("graph", ["dynamic", "static"])
def test_vn_dgcnn_float32_error_distribution(graph: str) -> None:
    """Float32 over 40 random clouds and models, not hand-picked ones: the typical error is
    ~1e-5 and at least 90% stay below 1e-4. Not all: a dynamic graph on features can swap a
    near-tied neighbour between the two rotated copies (the graph is discontinuous there), and
    the VN batch norm / leaky-ReLU amplify rounding in near-zero vectors."""
    errors = []
    for seed in range(40):
        P = clouds(1000 + seed, dtype=torch.float32)
        enc = calibrated(
            make("vn_dgcnn", torch.float32, seed=seed, graph=graph), clouds(2000 + seed, dtype=torch.float32)
        )
        R = rotations(3000 + seed, P.shape[0], torch.float32)
        with torch.no_grad():
            out, rot = enc(P), enc(rotate_rows(P, R))
        errors.append(max(max_rel(rot.F, rotate_rows(out.F, R)), max_rel(rot.G, out.G)))
    errors = np.array(errors)
    print(f"{graph}: median {np.median(errors):.1e}, max {errors.max():.1e}, above 1e-4: {(errors > 1e-4).sum()}/40")
    assert np.median(errors) < 3e-5
    assert (errors < 1e-4).mean() >= 0.9


def test_vn_dgcnn_with_self_loop_equivariant_float64() -> None:
    """The public graph (each point its own neighbour) is exactly equivariant too; only its
    float32 conditioning is worse (see EncoderConfig.self_loop), so it is checked in float64."""
    P = clouds(30)
    enc = calibrated(make("vn_dgcnn", self_loop=True), clouds(31))
    R = rotations(32, 3)
    with torch.no_grad():
        out, rot = enc(P), enc(rotate_rows(P, R))
    assert_not_trivial(out, enc)
    assert max_rel(rot.F, rotate_rows(out.F, R)) < 1e-9
    assert max_rel(rot.G, out.G) < 1e-9


@pytest.mark.parametrize("batch_statistics", [True, False], ids=["batch-statistics", "fixed-statistics"])
def test_vn_dgcnn_train_mode_batch_norm_keeps_equivariance(batch_statistics: bool) -> None:
    """Batch statistics come from norms, so they are the same for the rotated batch (even
    with one rotation per cloud): equivariance holds within a batch in train mode, and with
    fixed statistics too."""
    P = clouds(6, b=4)
    enc = make("vn_dgcnn", batch_statistics=batch_statistics).train()
    R = rotations(7, 4)
    out, rot = enc(P), enc(rotate_rows(P, R))
    assert_not_trivial(out, enc, *(() if batch_statistics else (1e-5, 1e-7)))
    assert max_rel(rot.F, rotate_rows(out.F, R)) < 1e-9
    assert max_rel(rot.G, out.G) < 1e-9


@pytest.mark.parametrize("kind", KINDS)
def test_fixed_statistics_make_a_cloud_independent_of_its_batch(kind: str) -> None:
    """``batch_statistics=False``: in train mode two clouds' features are the same in a batch of
    their own as in a larger one, and train-mode passes leave the batch norms' statistics at
    mean 0, variance 1; with batch statistics (the default) their batch-mates change them."""
    P = clouds(8, b=4)
    for batch_statistics in (True, False):
        enc = make(kind, batch_statistics=batch_statistics).train()
        alone, together = enc(P[:2]), enc(P)
        gap = max(max_rel(together.F[:2], alone.F), max_rel(together.G[:2], alone.G))
        if batch_statistics:
            assert gap > 1e-3
        else:
            assert gap < 1e-12
            assert enc.training and not any(m.training for m in bn_modules(enc))
            for m in bn_modules(enc):
                assert torch.equal(m.running_mean, torch.zeros_like(m.running_mean))
                assert torch.equal(m.running_var, torch.ones_like(m.running_var))
            assert together.F.abs().max() > 1e-5  # unnormalized features shrink, but are there


@pytest.mark.parametrize("kind", KINDS)
def test_encode_points_gives_forward_and_the_pooled_per_point_features(kind: str) -> None:
    """One pass gives forward's F and G and the per-point features (VN-DGCNN: equivariant
    and translation invariant; DGCNN: scalar channels)."""
    P = clouds(40)
    enc = calibrated(make(kind), clouds(41))
    R = rotations(42, 3)
    with torch.no_grad():
        (F, G), V = enc.encode_points(P)
        out = enc(P)
        (_, _), V_moved = enc.encode_points(rotate_rows(P, R) + 2.5)
    torch.testing.assert_close(F, out.F, atol=0, rtol=0)
    torch.testing.assert_close(G, out.G, atol=0, rtol=0)
    channels = TINY["channels"] * len(enc.config.block_layers)
    if kind == "vn_dgcnn":
        assert V.shape == (3, channels, 3, 48)
        assert V.abs().max() > 1e-3
        assert max_rel(V_moved, rotate_vn(V, R)) < 1e-9
    else:
        assert V.shape == (3, channels, 48)


@pytest.mark.parametrize("kind", KINDS)
def test_clouds_are_centred(kind: str) -> None:
    P = clouds(8)
    enc = calibrated(make(kind), clouds(9))
    shift = torch.tensor([[[0.7, -2.0, 3.5]], [[10.0, 0.0, -1.0]], [[0.0, 0.1, 0.0]]], dtype=torch.float64)
    with torch.no_grad():
        out, moved = enc(P), enc(P + shift)
    assert max_rel(moved.F, out.F) < 1e-9
    assert max_rel(moved.G, out.G) < 1e-9


def test_correlation_rotates_with_the_moving_cloud_only() -> None:
    P_fixed, P_moving = clouds(10), clouds(11)
    enc = calibrated(make("vn_dgcnn"), clouds(12))
    R_f, R_m = rotations(13, 3), rotations(14, 3)
    with torch.no_grad():
        G_f, F_m = enc(P_fixed).G, enc(P_moving).F
        C = correlation(G_f, F_m)
        C_moving_rotated = correlation(G_f, enc(rotate_rows(P_moving, R_m)).F)
        C_fixed_rotated = correlation(enc(rotate_rows(P_fixed, R_f)).G, F_m)
    torch.testing.assert_close(C, torch.bmm(G_f, F_m))  # a matrix product, not element-wise
    assert max_rel(C_moving_rotated, rotate_rows(C, R_m)) < 1e-9
    assert max_rel(C_fixed_rotated, C) < 1e-9


def test_dgcnn_is_not_equivariant() -> None:
    """The ablation is meaningful: the scalar DGCNN's F does not rotate with the cloud."""
    P = clouds(15)
    enc = calibrated(make("dgcnn"), clouds(16))
    R = rotations(17, 3)
    with torch.no_grad():
        out, rot = enc(P), enc(rotate_rows(P, R))
    assert out.F.abs().max() > 1e-3
    assert max_rel(rot.F, rotate_rows(out.F, R)) > 0.05
    assert max_rel(rot.G, out.G) > 1e-3


@pytest.mark.parametrize("width", [16, 64, 1024])
def test_parameter_counts_similar(width: int) -> None:
    counts = {
        kind: sum(p.numel() for p in build_encoder(EncoderConfig(kind=kind, width=width)).parameters())
        for kind in KINDS
    }
    ratio = counts["dgcnn"] / counts["vn_dgcnn"]
    print(f"width {width}: parameters {counts}, dgcnn / vn_dgcnn = {ratio:.2f}")
    assert 0.5 <= ratio <= 2.0


# ----------------------------------------------------------------------------- fused == plain
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("train", [True, False], ids=["train", "eval"])
@pytest.mark.parametrize(
    "overrides",
    [{}, {"concat_global_mean": True, "block_layers": (1, 3), "self_loop": True}],
    ids=["default", "variant"],
)
def test_fast_path_matches_plain_formulation(kind: str, train: bool, overrides: dict) -> None:
    """forward (edge features never built, fused batch-norm + leaky-ReLU with a closed-form
    backward) computes the same function, gradients and running statistics as the plain
    formulation (materialized [x_j - x_i, x_i], autograd)."""
    P = clouds(18)
    enc = make(kind, **overrides)
    if not train:
        calibrated(enc, clouds(19))
    enc.train(train)
    start = {k: v.clone() for k, v in enc.state_dict().items()}

    def run(fn):
        enc.load_state_dict(start)
        enc.zero_grad()
        F, G = fn(P)
        (F.sin().sum() + F.square().sum() + (G * G.detach().sign()).sum()).backward()
        grads = {n: p.grad.clone() for n, p in enc.named_parameters()}
        return F.detach(), G.detach(), grads, {k: v.clone() for k, v in enc.state_dict().items()}

    F1, G1, g1, s1 = run(enc.forward)
    F2, G2, g2, s2 = run(enc.forward_unfused)
    assert max_rel(F1, F2) < 1e-10 and max_rel(G1, G2) < 1e-10
    for name in g1:
        assert max_rel(g1[name], g2[name]) < 1e-8, name
    for name in s1:
        torch.testing.assert_close(s1[name], s2[name], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_gradients_flow_to_every_parameter(kind: str) -> None:
    enc = make(kind, dtype=torch.float32).train()
    P = clouds(20, dtype=torch.float32)
    F, G = enc(P)
    (F.sum() + G.sum()).backward()
    for name, p in enc.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().max() > 0, name


# ----------------------------------------------------------------------------- devices, dtypes
@pytest.mark.parametrize("kind", KINDS)
def test_device_and_dtype_follow_the_module(kind: str) -> None:
    enc = make(kind, dtype=torch.float32).eval()
    P = clouds(21, dtype=torch.float32)
    assert enc(P).F.dtype == torch.float32
    out64 = enc.double()(P.double())
    assert out64.F.dtype == out64.G.dtype == torch.float64
    meta = enc.to("meta")  # no device is hard-coded: shapes propagate on the meta device
    for train in (False, True):
        out = meta.train(train)(torch.empty(2, 32, 3, device="meta", dtype=torch.float64))
        assert out.F.device.type == "meta" and out.G.shape == (2, 16, 16)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@pytest.mark.parametrize("kind", KINDS)
def test_cuda_matches_cpu(kind: str) -> None:  # pragma: no cover - needs a GPU
    enc = calibrated(make(kind, dtype=torch.float64), clouds(22))
    P = clouds(23)
    with torch.no_grad():
        cpu = enc(P)
        gpu = enc.to("cuda")(P.to("cuda"))
    assert gpu.F.device.type == "cuda"
    assert max_rel(gpu.F.cpu(), cpu.F) < 1e-9 and max_rel(gpu.G.cpu(), cpu.G) < 1e-9
    enc.train()
    F, G = enc(P.to("cuda"))
    (F.sum() + G.sum()).backward()


# ----------------------------------------------------------------------------- VN layers
def vn_input(seed: int, shape: tuple[int, ...]) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


LAYER_SHAPES = [(2, 6, 3), (2, 6, 3, 10), (2, 6, 3, 10, 4)]


@pytest.mark.parametrize("shape", LAYER_SHAPES, ids=["pooled", "points", "edges"])
@pytest.mark.parametrize(
    "make_layer",
    [
        lambda: VNLinear(6, 5),
        lambda: VNLeakyReLU(6),
        lambda: VNLeakyReLU(6, share_nonlinearity=True),
        lambda: VNBatchNorm(6),
        lambda: VNBatchNorm(6).eval(),
        lambda: VNLinearLeakyReLU(6, 7),
        lambda: VNLinearLeakyReLU(6, 7, share_nonlinearity=True).eval(),
        lambda: VNLinearLeakyReLU(6, 7, batch_norm=False),
    ],
    ids=["linear", "leaky", "leaky-shared", "bn-train", "bn-eval", "lin-leaky", "lin-leaky-shared-eval", "lin-leaky-nobn"],
)  # fmt: skip
def test_vn_layer_equivariant(make_layer, shape: tuple[int, ...]) -> None:
    torch.manual_seed(0)
    layer = make_layer().double()
    x = vn_input(1, shape)
    R = rotations(2, shape[0])
    out = layer(x)
    assert out.shape[0] == shape[0] and out.shape[2:] == shape[2:]
    assert max_rel(layer(rotate_vn(x, R)), rotate_vn(out, R)) < 1e-10
    if isinstance(layer, VNLinearLeakyReLU) and len(shape) > 3:
        pooled = layer(x, pool=True)
        torch.testing.assert_close(pooled, vn_mean_pool(out))
        assert max_rel(layer(rotate_vn(x, R), pool=True), rotate_vn(pooled, R)) < 1e-10


def test_vn_leaky_relu_matches_definition() -> None:
    """Kept where <p, d> >= 0; otherwise slope * p + (1 - slope) * (p minus its d component)."""
    torch.manual_seed(0)
    layer = VNLeakyReLU(4, negative_slope=0.2).double()
    x = vn_input(3, (2, 4, 3, 50))
    d = layer.map_to_dir(x)
    dot = (x * d).sum(2, keepdim=True)
    projected = x - dot / ((d * d).sum(2, keepdim=True) + 1e-6) * d
    expected = torch.where(dot >= 0, x, 0.2 * x + 0.8 * projected)
    torch.testing.assert_close(layer(x), expected)
    assert (dot >= 0).any() and (dot < 0).any()


def test_vn_mean_pool_equivariant() -> None:
    x = vn_input(4, (3, 5, 3, 7, 4))
    R = rotations(5, 3)
    for dim in (-1, -2):
        assert max_rel(vn_mean_pool(rotate_vn(x, R), dim), rotate_vn(vn_mean_pool(x, dim), R)) < 1e-12


@pytest.mark.parametrize("normalize", [False, True])
@pytest.mark.parametrize("shape", [(3, 16, 3), (3, 16, 3, 9)], ids=["pooled", "points"])
def test_std_feature_invariant_frame_equivariant(normalize: bool, shape: tuple[int, ...]) -> None:
    torch.manual_seed(0)
    std = VNStdFeature(16, normalize_frame=normalize).double()
    x = vn_input(6, shape)
    R = rotations(7, 3)
    x_std, z = std(x)
    x_std_r, z_r = std(rotate_vn(x, R))
    assert x_std.shape == shape and z.shape == (3, 3, *shape[2:])
    assert max_rel(x_std_r, x_std) < 1e-10
    assert max_rel(z_r, rotate_vn(z, R)) < 1e-10
    if normalize:  # the frame vectors are orthonormal and right-handed
        frames = z.movedim(1, -1).movedim(1, -1) if len(shape) == 4 else z
        eye = torch.eye(3, dtype=torch.float64).expand_as(frames)
        torch.testing.assert_close(frames @ frames.transpose(-1, -2), eye)
        torch.testing.assert_close(torch.linalg.det(frames), torch.ones(frames.shape[:-2], dtype=torch.float64))


def test_batch_norm_matches_torch_and_updates_running_stats() -> None:
    bn, ref = VNBatchNorm(5).double(), nn.BatchNorm2d(5).double()
    with torch.no_grad():
        bn.weight.uniform_(0.5, 2)
        bn.bias.uniform_(-1, 1)
        ref.weight.copy_(bn.weight)
        ref.bias.copy_(bn.bias)
    x = vn_input(8, (4, 5, 3, 6, 2))
    norm = x.norm(dim=2) + 1e-6
    expected = x / norm.unsqueeze(2) * ref(norm).unsqueeze(2)
    torch.testing.assert_close(bn(x), expected)
    torch.testing.assert_close(bn.running_mean, ref.running_mean)
    torch.testing.assert_close(bn.running_var, ref.running_var)
    assert int(bn.num_batches_tracked) == 1
    with pytest.raises(ValueError, match="more than 1 value"):
        VNLinearLeakyReLU(5, 5).double()(vn_input(9, (1, 5, 3)))
    # the fused layer's statistics (momentum 0.1 and None = cumulative average) and plain ones alike
    for momentum in (0.1, None):
        plain, fused, ref = (
            VNBatchNorm(5, momentum=momentum),
            VNLinearLeakyReLU(5, 5),
            nn.BatchNorm2d(5, momentum=momentum),
        )
        fused.batchnorm.momentum = momentum
        with torch.no_grad():
            fused.weight[:5] = torch.eye(5)  # p = x, so all three normalize the norms of x
        for seed in (10, 11):
            x = vn_input(seed, (4, 5, 3, 6, 2)).float()
            plain(x)
            fused(x)
            ref(x.norm(dim=2) + 1e-6)
        for bn_ in (plain, fused.batchnorm):
            torch.testing.assert_close(bn_.running_mean, ref.running_mean)
            torch.testing.assert_close(bn_.running_var, ref.running_var)
            assert int(bn_.num_batches_tracked) == 2


# ----------------------------------------------------------------------------- graphs
def test_knn_indices_and_invariance() -> None:
    P = clouds(24, b=2, n=30)
    x = P.transpose(1, 2)  # (B, 3, N)
    with_self = knn(x, 5, include_self=True)
    assert with_self.shape == (2, 30, 5) and with_self.dtype == torch.int64
    dist = torch.cdist(P, P)
    expected = dist.topk(5, dim=-1, largest=False).indices
    assert torch.equal(with_self.sort(-1).values, expected.sort(-1).values)
    assert torch.equal(with_self[..., 0], torch.arange(30).expand(2, 30))  # itself first
    idx = knn(x, 5)  # default: itself left out, the next 5
    assert torch.equal(idx, knn(x, 6, include_self=True)[..., 1:])
    R = rotations(25, 2)
    assert torch.equal(knn(rotate_rows(P, R).transpose(1, 2), 5), idx)
    feats = vn_input(26, (2, 4, 3, 30))  # VN features: distance over all 3 C numbers
    assert torch.equal(knn(rotate_vn(feats, R), 5), knn(feats, 5))
    with pytest.raises(ValueError):
        knn(x, 30)
    knn(x, 30, include_self=True)


def test_graph_features_equivariant_and_fused_layer_equal() -> None:
    x = vn_input(27, (2, 4, 3, 20))
    R = rotations(28, 2)
    idx = knn(x, 6)
    e = graph_features(x, idx)
    assert e.shape == (2, 8, 3, 20, 6)
    torch.testing.assert_close(e[:, 4:], x.unsqueeze(-1).expand(-1, -1, -1, -1, 6))
    torch.testing.assert_close(e[:, :4] + e[:, 4:], gather_neighbours(x, idx))
    assert max_rel(graph_features(rotate_vn(x, R), idx), rotate_vn(e, R)) < 1e-12
    torch.manual_seed(0)
    layer = VNLinearLeakyReLU(8, 5).double()
    torch.testing.assert_close(layer.forward_graph(x, idx), layer(e))
    torch.testing.assert_close(layer.forward_graph(x, idx, pool=True), layer(e).mean(-1))
    y, c = vn_input(29, (2, 4, 3, 20)).requires_grad_(), vn_input(30, (2, 4, 3, 20)).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: gather_add_centre(a, b, idx), (y, c))


def test_fused_layer_gradcheck() -> None:
    """The closed-form backward of the fused batch-norm + leaky-ReLU, in train and eval mode,
    with per-channel and shared directions, pooled or not, against finite differences."""
    torch.manual_seed(0)
    for shared in (False, True):
        layer = VNLinearLeakyReLU(4, 3, share_nonlinearity=shared).double()
        with torch.no_grad():
            layer.batchnorm.weight.uniform_(0.5, 1.5)
            layer.batchnorm.bias.uniform_(-0.5, 0.5)
        x = vn_input(31, (2, 4, 3, 5)).requires_grad_()
        for train in (True, False):
            layer.train(train)
            for pool in (False, True):
                assert torch.autograd.gradcheck(lambda v: layer(v, pool=pool), (x,)), (shared, train, pool)
        layer.train()
        assert torch.autograd.gradcheck(
            lambda w, v: torch.func.functional_call(layer, {"weight": w}, (v,)),
            (layer.weight.detach().clone().requires_grad_(), x),
        )


# ----------------------------------------------------------------------------- property test
@settings(max_examples=40, deadline=None)
@given(
    b=st.integers(1, 3),
    c_in=st.integers(1, 6),
    c_out=st.integers(1, 6),
    spatial=st.lists(st.integers(1, 5), max_size=2),
    seed=st.integers(0, 2**31 - 1),
)
def test_vn_linear_equivariance_property(b: int, c_in: int, c_out: int, spatial: list[int], seed: int) -> None:
    torch.manual_seed(seed)
    layer = VNLinear(c_in, c_out).double()
    x = vn_input(seed, (b, c_in, 3, *spatial))
    R = rotations(seed, b)
    out = layer(x)
    assert out.shape == (b, c_out, 3, *spatial)
    torch.testing.assert_close(layer(rotate_vn(x, R)), rotate_vn(out, R), rtol=1e-10, atol=1e-12)
