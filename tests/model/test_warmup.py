"""The warm-up pose model: Kabsch, exact equivariance of the kabsch, frames and points heads, save/load, learning."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assemlm.config import Params, PoseHeadSettings
from assemlm.geometry.losses import pose_loss
from assemlm.geometry.pose import rt_from_pose9
from assemlm.geometry.rotations import kabsch, random_rotations
from assemlm.model.encoders import EncoderConfig
from assemlm.model.heads.points import CrossAttention, PointDescriptors
from assemlm.model.vn import VNLinear
from assemlm.model.warmup import WarmupPoseConfig, WarmupPoseModel

TINY = EncoderConfig(width=16, knn=6, channels=6)


def _clouds(batch: int = 2, n: int = 48, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    fixed = torch.randn(batch, n, 3, generator=g, dtype=torch.float64) * torch.tensor(
        [0.4, 0.3, 0.2], dtype=torch.float64
    )
    moving = torch.randn(batch, n, 3, generator=g, dtype=torch.float64) * torch.tensor(
        [0.1, 0.2, 0.3], dtype=torch.float64
    )
    return fixed, moving


def _fit(model, fixed, moving, target, steps: int, part: str) -> list[float]:
    """``steps`` full-batch Adam steps (lr 1e-3) on one part of the pose loss; the losses."""
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(steps):
        loss = getattr(pose_loss(model(fixed, moving), target), part)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    return losses


def test_kabsch_recovers_a_rotation():
    R = torch.from_numpy(random_rotations(np.random.default_rng(0), 4))
    a = torch.randn(4, 10, 3, dtype=torch.float64)
    torch.testing.assert_close(kabsch(a, a @ R.transpose(1, 2)), R, atol=1e-10, rtol=0)


def _perturbed_model(**config) -> WarmupPoseModel:
    """A float64 model in eval mode whose zero-initialized gates got random weights too."""
    torch.manual_seed(0)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, vectors=8, **config)).double()
    for p in model.parameters():
        p.data.add_(0.1 * torch.randn_like(p))
    return model.eval()


EQUIVARIANT_HEADS = [
    {"head": "kabsch"},
    {"head": "frames"},
    {"head": "points"},
    {"head": "points", "global_axes": True},
    {"head": "points", "cross_attention": 2},
    {"head": "points", "global_axes": True, "cross_attention": 2},
    {"head": "points", "contact": True},
    {"head": "points", "global_axes": True, "cross_attention": 2, "contact": True},
    {"head": "points", "vector_offsets": True},
    {"head": "points", "global_axes": True, "cross_attention": 2, "contact": True, "vector_offsets": True},
]


@pytest.mark.parametrize("head_config", EQUIVARIANT_HEADS, ids=lambda c: "-".join(f"{k}={v}" for k, v in c.items()))
def test_equivariant_heads_are_equivariant_to_both_clouds(head_config):
    """Rotating and moving the fixed cloud (Q_f, s) and the moving one (Q_m, u) moves the
    predicted placement of the moving part exactly with the fixed cloud."""
    model = _perturbed_model(**head_config)
    fixed, moving = _clouds()
    rng = np.random.default_rng(1)
    Q_f, Q_m = (torch.from_numpy(random_rotations(rng, 2)) for _ in range(2))
    s, u = torch.randn(2, 1, 3, dtype=torch.float64), torch.randn(2, 1, 3, dtype=torch.float64)
    with torch.no_grad():
        R, t = rt_from_pose9(model(fixed, moving))
        R2, t2 = rt_from_pose9(model(fixed @ Q_f.transpose(1, 2) + s, moving @ Q_m.transpose(1, 2) + u))
    placed = moving @ R.transpose(1, 2) + t[:, None]
    placed2 = (moving @ Q_m.transpose(1, 2) + u) @ R2.transpose(1, 2) + t2[:, None]
    torch.testing.assert_close(placed2, placed @ Q_f.transpose(1, 2) + s, atol=1e-6, rtol=0)


@pytest.mark.parametrize("vector_offsets", [False, True])
def test_the_points_head_mirrors_its_offset_with_a_mirrored_fixed_cloud(vector_offsets):
    """Mirroring the fixed cloud (a reflection M, det -1) mirrors the predicted centroid of
    the placed moving part exactly: the descriptors are reflection invariant (VN features
    alone; the VN vectors of ``vector_offsets`` are mirrored with the cloud). This is what
    ``mirror-symmetry-floor`` charges such a head."""
    model = _perturbed_model(head="points", vector_offsets=vector_offsets)
    fixed, moving = _clouds()
    M = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)) @ torch.from_numpy(
        random_rotations(np.random.default_rng(3), 1)[0]
    )
    with torch.no_grad():
        R, t = rt_from_pose9(model(fixed, moving))
        R2, t2 = rt_from_pose9(model(fixed @ M.T, moving))
    centroid = (moving.mean(dim=1, keepdim=True) @ R.transpose(1, 2))[:, 0] + t
    centroid2 = (moving.mean(dim=1, keepdim=True) @ R2.transpose(1, 2))[:, 0] + t2
    gap = (centroid2 - centroid @ M.T).abs().max().item()
    assert gap < 1e-9, gap


def test_global_axes_are_each_points_coordinates_along_the_clouds_mean_combinations():
    """The last d + d^2 descriptors (before the layer norm) are <Ubar_i, p> and the Gram
    matrix of Ubar, Ubar = the cloud's mean of U = W V, computed here by hand."""
    torch.manual_seed(0)
    d, c, n = 3, 5, 7
    describe = PointDescriptors(channels=c, equivariant=True, d=d, global_axes=True).double()
    describe.norm = torch.nn.Identity()
    V = torch.randn(2, c, 3, n, dtype=torch.float64)
    p = torch.randn(2, n, 3, dtype=torch.float64)
    q = describe(V, p)
    assert q.shape == (2, n, 2 * (d * d + d) + 1) == (2, n, describe.size)
    U = describe.mix(V)
    axes = U.mean(dim=-1)  # (2, d, 3)
    for b in range(2):
        for i in range(d):
            torch.testing.assert_close(q[b, :, d * d + d + 1 + i], p[b] @ axes[b, i], atol=1e-12, rtol=0)
        for point in range(n):
            torch.testing.assert_close(q[b, point, -d * d :], (axes[b] @ axes[b].T).flatten(), atol=1e-12, rtol=0)
    assert isinstance(describe.mix, VNLinear)


def test_removed_options_load_at_their_old_defaults_and_are_refused_when_on():
    saved = WarmupPoseConfig(head="points").model_dump() | {"chiral": False, "self_attention": 0}
    assert WarmupPoseConfig.model_validate(saved) == WarmupPoseConfig(head="points")
    for name, on in (("chiral", True), ("self_attention", 2)):
        with pytest.raises(ValueError, match=f"{name}: this option was removed"):
            WarmupPoseConfig.model_validate(saved | {name: on})


def test_cross_attention_reads_the_moving_points():
    """With one moving point every fixed point reads exactly its value; the read-out does
    not depend on the order of the moving points."""
    torch.manual_seed(0)
    attend = CrossAttention(d_in=6, heads=2).double()
    q_f = torch.randn(3, 5, 6, dtype=torch.float64)
    one = torch.randn(3, 1, 6, dtype=torch.float64)
    torch.testing.assert_close(attend(q_f, one), attend.value(one).expand(-1, 5, -1), atol=1e-12, rtol=0)
    q_m = torch.randn(3, 9, 6, dtype=torch.float64)
    out = attend(q_f, q_m)
    assert out.shape == (3, 5, 2 * CrossAttention.head_dim)
    torch.testing.assert_close(attend(q_f, q_m[:, torch.randperm(9)]), out, atol=1e-12, rtol=0)
    assert (attend(q_f, q_m + 1.0) - out).abs().max() > 1e-3


@pytest.mark.parametrize(
    "head_config",
    [
        {"head": "kabsch"},
        {"head": "frames"},
        {"head": "mlp"},
        {"head": "points"},
        {"head": "points", "global_axes": True, "cross_attention": 2},
        {"head": "points", "global_axes": True, "cross_attention": 2, "contact": True, "vector_offsets": True},
    ],
    ids=lambda c: "-".join(f"{k}={v}" for k, v in c.items()),
)
def test_save_and_load_give_identical_outputs(head_config, tmp_path):
    torch.manual_seed(0)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, hidden=32, **head_config)).eval()
    fixed, moving = (c.float() for c in _clouds())
    model.save_pretrained(tmp_path / "ckpt")
    loaded = WarmupPoseModel.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.config == model.config
    with torch.no_grad():
        torch.testing.assert_close(loaded(fixed, moving), model(fixed, moving), atol=0, rtol=0)


def test_float16_weights_load_back_as_the_rounded_float32_ones(tmp_path):
    torch.manual_seed(0)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, hidden=32, head="points", contact=True))
    model.save_pretrained(tmp_path / "fp32")
    model.save_pretrained(tmp_path / "fp16", weights_dtype=torch.float16)
    size = {name: (tmp_path / name / "model.safetensors").stat().st_size for name in ("fp32", "fp16")}
    assert size["fp16"] < 0.6 * size["fp32"]
    loaded = WarmupPoseModel.from_pretrained(tmp_path / "fp16")
    for (name, stored), original in zip(loaded.state_dict().items(), model.state_dict().values()):
        assert stored.dtype == original.dtype, name
        expected = original.half().to(original.dtype) if original.is_floating_point() else original
        torch.testing.assert_close(stored, expected, atol=0, rtol=0, msg=name)
    assert any(not (a == b).all() for a, b in zip(loaded.parameters(), model.parameters()))


def test_contact_logits_are_invariant_and_follow_their_points():
    """Rotating and moving either cloud leaves every point's contact logit unchanged;
    permuting a cloud's points permutes its logits."""
    model = _perturbed_model(head="points", global_axes=True, cross_attention=2, contact=True)
    fixed, moving = _clouds()
    rng = np.random.default_rng(5)
    Q_f, Q_m = (torch.from_numpy(random_rotations(rng, 2)) for _ in range(2))
    s, u = torch.randn(2, 1, 3, dtype=torch.float64), torch.randn(2, 1, 3, dtype=torch.float64)
    perm = torch.randperm(fixed.shape[1])
    with torch.no_grad():
        pose9, logits_f, logits_m = model(fixed, moving, return_contacts=True)
        _, moved_f, moved_m = model(
            fixed @ Q_f.transpose(1, 2) + s, moving @ Q_m.transpose(1, 2) + u, return_contacts=True
        )
        _, permuted_f, _ = model(fixed[:, perm], moving, return_contacts=True)
        torch.testing.assert_close(model(fixed, moving), pose9, atol=0, rtol=0)
    assert logits_f.shape == fixed.shape[:2] and logits_m.shape == moving.shape[:2]
    torch.testing.assert_close(moved_f, logits_f, atol=1e-6, rtol=0)
    torch.testing.assert_close(moved_m, logits_m, atol=1e-6, rtol=0)
    torch.testing.assert_close(permuted_f, logits_f[:, perm], atol=1e-6, rtol=0)


def test_contact_needs_the_points_head_and_return_contacts_needs_contact():
    with pytest.raises(ValueError, match="contact needs head 'points'"):
        WarmupPoseConfig(encoder=TINY, head="mlp", contact=True)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, head="points", vectors=4, hidden=32))
    with pytest.raises(ValueError, match="return_contacts needs a model built with contact=True"):
        model(*(c.float() for c in _clouds()), return_contacts=True)


def test_the_head_settings_come_from_the_params_as_they_are():
    """One declaration (``config.PoseHeadSettings``): every head field of ``params.warmup``
    reaches the model's config unchanged, non-default values included."""
    settings = {
        "head": "points",
        "hidden": 48,
        "vectors": 5,
        "point_descriptors": 3,
        "global_axes": True,
        "cross_attention": 2,
        "vector_offsets": True,
        "relative_position": True,
    }
    assert set(settings) == set(PoseHeadSettings.model_fields)
    params = Params.model_validate({"warmup": settings | {"contact_loss_weight": 0.5}})
    config = WarmupPoseConfig.from_params(params)
    assert {name: getattr(config, name) for name in settings} == settings and config.contact
    assert config.encoder == EncoderConfig.from_params(params)
    with pytest.raises(ValueError, match="unknown head 'nope'"):
        WarmupPoseConfig.from_params(Params.model_validate({"warmup": {"head": "nope"}}))


def test_bad_checkpoints_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="config.json: missing"):
        WarmupPoseModel.from_pretrained(tmp_path)
    WarmupPoseModel(WarmupPoseConfig(encoder=TINY)).save_pretrained(tmp_path)
    (tmp_path / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(ValueError, match="model.safetensors: cannot load"):
        WarmupPoseModel.from_pretrained(tmp_path)
    (tmp_path / "config.json").write_text('{"head": "nope"}')
    with pytest.raises(ValueError, match="config.json: not a warm-up checkpoint config"):
        WarmupPoseModel.from_pretrained(tmp_path)


@pytest.mark.parametrize("head", ["mlp", "kabsch", "frames", "points"])
def test_a_few_steps_fit_a_tiny_batch(head):
    """Behaviour, not speed: 120 Adam steps on 4 fixed pairs lower the pose loss a lot."""
    torch.manual_seed(0)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, head=head, vectors=8, hidden=64))
    fixed, moving = (c.float() for c in _clouds(batch=4))
    R = torch.from_numpy(random_rotations(np.random.default_rng(2), 4)).float()
    target = torch.cat([torch.randn(4, 3) * 0.2, R[:, :, 0], R[:, :, 1]], dim=1)
    losses = _fit(model, fixed, moving, target, steps=120, part="total")
    assert np.isfinite(losses).all() and losses[-1] < 0.6 * losses[0], losses[::10]


def test_evaluation_matches_training_once_the_running_statistics_settle():
    """The encoder sees fixed and moving clouds as one batch, so the batch norms' running
    averages settle on the statistics used in training: after enough training-mode passes
    over one batch, eval-mode outputs equal training-mode ones up to the running average's
    unbiased variance (a factor 384 / 383 here). Encoding the two kinds of cloud in separate
    calls normalizes each by its own statistics in training only (differences of ~0.1)."""
    torch.manual_seed(0)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, head="mlp", hidden=32)).double()
    fixed, moving = _clouds(batch=4)
    moving = moving * 0.3 + 0.5  # a different scale and offset than the fixed clouds
    with torch.no_grad():
        for _ in range(300):
            train_out = model(fixed, moving)
        model.eval()
        torch.testing.assert_close(model(fixed, moving), train_out, atol=2e-3, rtol=0)


def test_points_head_rotation_loss_does_not_train_the_encoder():
    """The points head's rotation branch reads detached descriptors: the rotation loss
    reaches only the rotation branch's weights, the translation loss reaches the encoder."""
    torch.manual_seed(0)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, head="points", vectors=4, hidden=32))
    fixed, moving = (c.float() for c in _clouds())
    R = torch.from_numpy(random_rotations(np.random.default_rng(3), 2)).float()
    target = torch.cat([torch.randn(2, 3) * 0.2, R[:, :, 0], R[:, :, 1]], dim=1)
    loss = pose_loss(model(fixed, moving), target)
    named = dict(model.named_parameters())
    rotation = dict(
        zip(named, torch.autograd.grad(loss.rotation, list(named.values()), retain_graph=True, allow_unused=True))
    )
    translation = dict(zip(named, torch.autograd.grad(loss.translation, list(named.values()), allow_unused=True)))
    reached = {n for n, g in rotation.items() if g is not None and g.abs().max() > 0}
    assert reached and all(n.startswith("head.read.rotation_") for n in reached), reached
    assert translation["encoder.blocks.0.0.weight"].abs().max() > 0


def test_points_head_starts_inside_the_fixed_part():
    """With the second direction's gain at its initial zero, the placed centroid is a convex
    combination of fixed points: inside the fixed cloud's bounding box (here far from the
    origin)."""
    torch.manual_seed(0)
    model = WarmupPoseModel(WarmupPoseConfig(encoder=TINY, head="points", vectors=4, hidden=32)).double().eval()
    fixed, moving = _clouds(batch=3)
    fixed = fixed + torch.tensor([3.0, -1.0, 0.5], dtype=torch.float64)
    with torch.no_grad():
        R, t = rt_from_pose9(model(fixed, moving))
    placed = (moving @ R.transpose(1, 2) + t[:, None]).mean(dim=1)
    assert (placed >= fixed.amin(dim=1) - 1e-9).all() and (placed <= fixed.amax(dim=1) + 1e-9).all()


@pytest.mark.parametrize(
    "options",
    [{}, {"global_axes": True, "cross_attention": 2}, {"contact": True, "vector_offsets": True}],
    ids=["plain", "global-cross", "contact-vector-offsets"],
)
def test_points_head_on_the_plain_dgcnn_encoder_trains_and_reloads(options, tmp_path):
    """The "w/o equivariance" ablation behind the points head (scalar per-point features):
    proper rotations, a lower loss after a few steps, identical outputs after reloading."""
    torch.manual_seed(0)
    config = WarmupPoseConfig(
        encoder=TINY.model_copy(update={"kind": "dgcnn"}), head="points", vectors=4, hidden=32, **options
    )
    model = WarmupPoseModel(config)
    fixed, moving = (c.float() for c in _clouds(batch=4))
    target = torch.cat(
        [torch.randn(4, 3) * 0.2, torch.eye(3)[:, 0].expand(4, 3), torch.eye(3)[:, 1].expand(4, 3)], dim=1
    )
    losses = _fit(model, fixed, moving, target, steps=60, part="translation")
    assert losses[-1] < 0.8 * losses[0], losses[::10]
    model.eval()
    R, _ = rt_from_pose9(model(fixed, moving).detach().double())
    torch.testing.assert_close(
        R @ R.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(4, 3, 3), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(4, dtype=torch.float64), atol=1e-5, rtol=0)
    model.save_pretrained(tmp_path / "ckpt")
    loaded = WarmupPoseModel.from_pretrained(tmp_path / "ckpt").eval()
    with torch.no_grad():
        torch.testing.assert_close(loaded(fixed, moving), model(fixed, moving), atol=0, rtol=0)


# ----------------------------------------------------------------------------- heads as plug-ins
def test_heads_are_found_by_name_and_an_unknown_one_is_refused():
    from assemlm.model.heads import HEADS

    assert set(HEADS) == {"mlp", "kabsch", "frames", "points"}
    with pytest.raises(ValueError, match=r"unknown head 'cnn'; registered: \['frames', 'kabsch', 'mlp', 'points'\]"):
        WarmupPoseConfig(encoder=TINY, head="cnn")


@pytest.mark.parametrize("head", ["mlp", "kabsch", "frames", "points"])
def test_a_model_saved_before_heads_were_plug_ins_loads(head: str):
    """Weights kept at the model's top level (``point_head.*``, ``mlp.*``, ``norm.*``, ...)
    load into ``head.*`` and give the same poses."""
    model = _perturbed_model(head=head)
    legacy = {}
    for key, value in model.state_dict().items():
        for old, new in model.head.legacy_prefixes.items():
            if key.startswith(f"head.{new}"):
                key = old + key[len(f"head.{new}") :]
                break
        legacy[key] = value
    assert not any(k.startswith("head.") for k in legacy), sorted(legacy)
    fresh = WarmupPoseModel(model.config).double().eval()
    fresh.load_state_dict(legacy)
    fixed, moving = _clouds()
    torch.testing.assert_close(fresh(fixed, moving), model(fixed, moving), rtol=0, atol=0)
