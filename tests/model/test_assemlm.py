"""AssemLM on the tiny Qwen3-VL: prompt layout, labels, M-RoPE positions, save/reload,
decoding, the ablation switches, the paper-size build on the meta device, and loading a
backbone through a Qwen3-VL checkpoint directory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from assemlm.config import PROJECT_ROOT, load_params
from assemlm.geometry.tokenizer import NUM_POSE_BINS, POSE_LENGTH, SPECIAL_TOKENS, PoseTokenizer
from assemlm.model import backbone as bb
from assemlm.model.assemlm import AssemLMConfig, AssemLMForPosePrediction
from assemlm.model.decoding import PoseTokenConstraint, decode_poses, predict_samples
from assemlm.model.encoders import DGCNNEncoder, EncoderConfig
from assemlm.model.factory import build_assemlm, load_assemlm, load_vlm, save_assemlm, save_backbone
from assemlm.model.processor import IGNORE_INDEX, PoseSample

TINY = {"model.encoder_width": 16, "model.knn": 4, "model.tokens_per_cloud": 4, "bench.manual_size": 64}
POINTS = 48


def tiny_params(**extra):
    return load_params(PROJECT_ROOT / "params.yaml", overrides=TINY | extra)


def distinct_pose_rows(model: AssemLMForPosePrediction, seed: int = 0) -> None:
    """Give the (mean-initialized, identical) pose-token rows seeded noise, so answers vary."""
    g = torch.Generator().manual_seed(seed)
    weight = model.get_input_embeddings().weight
    with torch.no_grad():
        weight[model.pose_ids] += 0.5 * torch.randn(NUM_POSE_BINS, weight.shape[1], generator=g)


def samples(n: int, seed: int = 0, labels: bool = True, points: int = POINTS) -> list[PoseSample]:
    rng = np.random.default_rng(seed)
    return [
        PoseSample(
            rng.normal(size=(points, 3)).astype(np.float32),
            rng.normal(size=(points, 3)).astype(np.float32),
            rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
            rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
            "Put the leg under the seat." + " Carefully." * i,
            rng.integers(0, NUM_POSE_BINS, POSE_LENGTH) if labels else None,
        )
        for i in range(n)
    ]


@pytest.fixture(scope="module")
def tiny():
    model, processor = build_assemlm(tiny_params())
    distinct_pose_rows(model)
    return model.eval(), processor


# ----------------------------------------------------------------------------- prompt and labels
def test_placeholders_match_the_point_and_image_tokens(tiny):
    model, processor = tiny
    batch = processor(samples(3))
    per_row = (batch["input_ids"] == model.config.pointcloud_token_id).sum(dim=1)
    assert per_row.tolist() == [2 * model.config.tokens_per_cloud] * 3
    assert model.point_tokens(batch["fixed_cloud"], batch["moving_cloud"]).shape[1] == per_row[0]
    image_tokens = (batch["input_ids"] == model.config.vlm_config.image_token_id).sum()
    merge = processor.image_processor.merge_size**2
    assert int(image_tokens) == int(batch["image_grid_thw"].prod(-1).sum() // merge)
    assert bb.visual_tokens(64, model.config.vlm_config) * 6 == int(image_tokens)  # 2 images x 3 samples
    assert torch.equal(batch["mm_token_type_ids"].bool(), batch["input_ids"] == model.config.vlm_config.image_token_id)


def test_only_the_nine_pose_positions_carry_labels_and_the_loss_is_their_cross_entropy(tiny):
    model, processor = tiny
    items = samples(2)
    batch = processor(items)
    labels = batch["labels"]
    for row, item in zip(labels, items):
        kept = row[row != IGNORE_INDEX]
        assert kept.tolist() == model.pose_ids[torch.as_tensor(item.pose_bins)].tolist()
    # Left padding: each row's answer sits right before its final <|im_end|>.
    assert (labels[:, -1] == IGNORE_INDEX).all() and (labels[:, -10:-1] != IGNORE_INDEX).all()
    with torch.no_grad():
        loss = model(**batch).loss
        full = model(**{k: v for k, v in batch.items() if k != "labels"}, logits_to_keep=labels.shape[1]).logits
    where = labels[:, 1:] != IGNORE_INDEX
    expected = torch.nn.functional.cross_entropy(full[:, :-1][where], labels[:, 1:][where])
    torch.testing.assert_close(loss, expected, rtol=1e-5, atol=1e-5)


def test_switches_drop_the_manual_and_the_instruction():
    model, processor = build_assemlm(tiny_params(**{"model.use_manual": False, "model.use_instruction": False}))
    batch = processor(samples(1))
    text = processor.tokenizer.decode(batch["input_ids"][0])
    assert "pixel_values" not in batch and "<|image_pad|>" not in text and "manual" not in text
    assert "Put the leg" not in text and "<PC_START>" in text
    assert model(**batch).loss.isfinite()


def test_deepstack_switch_changes_the_output_and_dgcnn_switch_the_encoder(tiny):
    model, processor = tiny
    batch = processor(samples(1))
    off = AssemLMForPosePrediction(AssemLMConfig(**(model.config.to_dict() | {"use_deepstack": False})))
    off.load_state_dict(model.state_dict())
    off.eval()
    with torch.no_grad():
        assert not torch.allclose(model(**batch).loss, off(**batch).loss)
    dgcnn, _ = build_assemlm(tiny_params(**{"model.encoder": "dgcnn"}))
    assert isinstance(dgcnn.point_encoder, DGCNNEncoder)


def test_new_token_embeddings_start_at_the_mean_of_the_original_ones():
    vlm = load_vlm("tiny", seed=3)
    tokenizer = bb.load_tokenizer()
    original = len(tokenizer)
    from assemlm.model.factory import init_new_embeddings
    from assemlm.model.processor import add_special_tokens

    assert add_special_tokens(tokenizer) == len(SPECIAL_TOKENS)
    init_new_embeddings(vlm, tokenizer, original)
    weight = vlm.get_input_embeddings().weight
    mean = weight[:original].mean(dim=0)
    torch.testing.assert_close(weight[original : len(tokenizer)], mean.expand(len(SPECIAL_TOKENS), -1))
    assert vlm.lm_head.weight.data_ptr() == weight.data_ptr()  # tied, so the output rows too


# ----------------------------------------------------------------------------- positions
def test_embeds_with_computed_position_ids_equal_the_backbones_input_ids_path(tiny):
    model, processor = tiny
    image = samples(1)[0].manual_before
    vision = processor.image_processor(images=[image], return_tensors="pt")
    n = int(vision["image_grid_thw"].prod() // processor.image_processor.merge_size**2)
    text = processor._text
    ids = torch.tensor(
        [
            text("<|im_start|>user\n")
            + [processor._vision_start]
            + [processor.image_pad_id] * n
            + [processor._vision_end]
            + text("Which part goes where?<|im_end|>\n")
        ]
    )
    mask, types = torch.ones_like(ids), (ids == processor.image_pad_id).long()
    with torch.no_grad():
        reference = model.vlm(
            input_ids=ids,
            attention_mask=mask,
            pixel_values=vision["pixel_values"],
            image_grid_thw=vision["image_grid_thw"],
            mm_token_type_ids=types,
        ).logits
        embeds, positions, visual, deepstack = model.embed(
            ids, mask, None, None, vision["pixel_values"], vision["image_grid_thw"], types
        )
        ours = model.pose_logits(
            model.language_model(
                inputs_embeds=embeds,
                attention_mask=mask,
                position_ids=positions,
                visual_pos_masks=visual,
                deepstack_visual_embeds=deepstack,
            ).last_hidden_state
        )
        plain = model.pose_logits(
            model.language_model(
                inputs_embeds=embeds, attention_mask=mask, visual_pos_masks=visual, deepstack_visual_embeds=deepstack
            ).last_hidden_state
        )
    torch.testing.assert_close(ours, reference, rtol=0, atol=1e-6)
    # Without the M-RoPE ids (1-D positions for the image tokens) the logits differ.
    assert (plain - reference).abs().max() > 1e-3


# ----------------------------------------------------------------------------- save / load
def test_save_and_reload_give_identical_outputs(tiny, tmp_path):
    model, processor = tiny
    save_assemlm(model, processor, tmp_path / "m")
    again, processor2 = load_assemlm(tmp_path / "m")
    batch = processor(samples(2))
    assert torch.equal(processor2(samples(2))["input_ids"], batch["input_ids"])
    assert again.pose_ids.tolist() == model.pose_ids.tolist()
    with torch.no_grad():
        assert torch.equal(model(**batch).loss, again(**batch).loss)
    prompt = processor(samples(2, labels=False))
    a, b = decode_poses(model, prompt), decode_poses(again, prompt)
    assert np.array_equal(a.tokens, b.tokens) and np.array_equal(a.expected_bins, b.expected_bins)


def test_a_broken_checkpoint_is_a_clear_error(tiny, tmp_path):
    model, processor = tiny
    directory = save_assemlm(model, processor, tmp_path / "m")
    weights = directory / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:1000])
    with pytest.raises(ValueError, match="model.safetensors|cannot load"):
        load_assemlm(directory)
    (directory / "tokenizer.json").unlink()
    with pytest.raises(ValueError, match="tokenizer.json"):
        load_assemlm(directory)


def test_a_tiny_backbone_loads_through_the_qwen3_vl_directory_path(tmp_path):
    vlm = load_vlm("tiny", seed=0)
    save_backbone(vlm, bb.load_tokenizer(), tmp_path / "qwen3-vl-tiny")
    assert {"config.json", "model.safetensors", "tokenizer.json", "preprocessor_config.json"} <= {
        p.name for p in (tmp_path / "qwen3-vl-tiny").iterdir()
    }
    from_tiny, processor = build_assemlm(tiny_params())
    from_dir, _ = build_assemlm(tiny_params(**{"model.backbone": str(tmp_path / "qwen3-vl-tiny")}))
    assert from_dir.config.vlm_config.model_type == "qwen3_vl"
    # Wrapping keeps the loaded weights (no re-initialization); only the new token rows changed.
    original = len(bb.load_tokenizer())
    for name, value in vlm.state_dict().items():
        loaded = from_dir.vlm.state_dict()[name]
        if name.endswith(("embed_tokens.weight", "lm_head.weight")):
            value, loaded = value[:original], loaded[:original]
        assert torch.equal(value, loaded), name
    for (name, a), (_, b) in zip(from_tiny.vlm.state_dict().items(), from_dir.vlm.state_dict().items()):
        assert torch.equal(a, b), name
    from_tiny.point_encoder.load_state_dict(from_dir.point_encoder.state_dict())
    for m in (from_tiny, from_dir):
        m.moving_projector.load_state_dict(from_dir.moving_projector.state_dict())
        m.fixed_projector.load_state_dict(from_dir.fixed_projector.state_dict())
    batch = processor(samples(1))
    with torch.no_grad():
        assert torch.equal(from_tiny.eval()(**batch).loss, from_dir.eval()(**batch).loss)


def test_a_directory_that_is_no_qwen3_vl_checkpoint_is_named(tmp_path):
    with pytest.raises(ValueError, match=str(tmp_path)):
        load_vlm(str(tmp_path))


def test_the_paper_size_model_builds_on_the_meta_device():
    config = bb.paper_backbone_config()
    assert bb.describe(config) == {
        "text_hidden": 2048,
        "text_layers": 28,
        "heads": 16,
        "kv_heads": 8,
        "head_dim": 128,
        "vocab": 151_936,
        "tied_embeddings": True,
        "vision_depth": 24,
        "vision_hidden": 1024,
        "vision_mlp": 4096,
        "vision_heads": 16,
        "patch": 16,
        "spatial_merge": 2,
        "deepstack": [5, 11, 17],
    }
    encoder = EncoderConfig(width=1024, knn=20)
    ids = list(range(151_669, 151_669 + NUM_POSE_BINS))
    assemlm_config = AssemLMConfig(
        vlm_config=config,
        encoder_config=encoder.model_dump(mode="json"),
        tokens_per_cloud=256,
        manual_size=576,
        pointcloud_token_id=151_870,
        pose_token_ids=ids,
        im_end_token_id=151_645,
        pad_token_id=151_643,
    )
    with torch.device("meta"):
        model = AssemLMForPosePrediction(assemlm_config)
    total = sum(p.numel() for p in model.parameters())
    parts = {
        name: sum(p.numel() for p in getattr(model, name).parameters())
        for name in ("vlm", "point_encoder", "moving_projector", "fixed_projector")
    }
    print(f"paper-size AssemLM: {total:,} parameters ({parts})")
    assert all(p.is_meta for p in model.parameters())
    assert 2.0e9 < parts["vlm"] < 2.3e9  # Qwen3-VL-2B (tied embedding counted once)
    assert total == sum(parts.values())
    assert bb.visual_tokens(576, config) == 324


# ----------------------------------------------------------------------------- decoding
def test_the_constraint_leaves_only_pose_tokens():
    ids = torch.tensor([5, 9, 11])
    scores = torch.randn(4, 20)
    scores[:, 0] = 100.0
    out = PoseTokenConstraint(ids)(None, scores)
    assert set(out.argmax(dim=-1).tolist()) <= {5, 9, 11}
    assert torch.isinf(out[:, [0, 1, 2]]).all() and torch.equal(out[:, ids], scores[:, ids])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constrained_decoding_always_yields_nine_pose_tokens(tiny, seed):
    model, processor = tiny
    prompt = processor(samples(3, seed=seed, labels=False))
    decoded = decode_poses(model, prompt, "constrained")
    assert decoded.tokens.shape == (3, POSE_LENGTH) and decoded.parsed.all()
    assert np.isin(decoded.tokens, model.pose_ids.numpy()).all()
    assert ((decoded.bins >= 0) & (decoded.bins < NUM_POSE_BINS)).all()


def test_kv_cache_decoding_equals_recomputing_the_whole_sequence(tiny):
    model, processor = tiny
    prompt = processor(samples(2, labels=False))
    decoded = decode_poses(model, prompt)
    tokens = torch.as_tensor(decoded.tokens)
    full = dict(prompt)
    full["input_ids"] = torch.cat([prompt["input_ids"], tokens], dim=1)
    full["attention_mask"] = torch.cat([prompt["attention_mask"], torch.ones_like(tokens)], dim=1)
    full["mm_token_type_ids"] = torch.cat([prompt["mm_token_type_ids"], torch.zeros_like(tokens)], dim=1)
    with torch.no_grad():
        logits = model(**full, logits_to_keep=POSE_LENGTH + 1).logits[:, :-1]
    recomputed = model.pose_ids[logits[..., model.pose_ids].argmax(dim=-1)]
    assert torch.equal(recomputed, tokens)


def test_expected_value_decoding_is_the_softmax_weighted_bin(tiny):
    model, processor = tiny
    prompt = processor(samples(1, labels=False))
    decoded = decode_poses(model, prompt)
    with torch.no_grad():
        first = model(**prompt, logits_to_keep=1).logits[0, -1, model.pose_ids].double()
    expected = float(torch.softmax(first, 0) @ torch.arange(NUM_POSE_BINS, dtype=torch.float64))
    assert decoded.expected_bins[0, 0] == pytest.approx(expected, rel=1e-5)
    pose = decoded.pose9(PoseTokenizer(1.0), expected_value=True)
    assert pose[0, 0] == pytest.approx(expected / 100 - 1, rel=1e-5)


def test_free_decoding_counts_an_answer_that_is_no_pose_as_a_parse_failure():
    model, processor = build_assemlm(tiny_params())  # untrained: pose rows identical, text wins
    prompt = processor(samples(2, labels=False))
    free = decode_poses(model.eval(), prompt, "free")
    constrained = decode_poses(model, prompt, "constrained")
    assert constrained.parsed.all()
    assert not free.parsed.any() and (free.bins == -1).all()
    pose, parsed, bins = predict_samples(model, processor, samples(2, labels=False), "free")
    assert not parsed.any() and np.array_equal(pose, np.tile([0.0, 0, 0, 1, 0, 0, 0, 1, 0], (2, 1)))
    assert (bins == -1).all()


def test_bad_inputs_are_clear_errors(tiny):
    _, processor = tiny
    good = samples(1)[0]
    cases = {
        "NaN": PoseSample(np.full((POINTS, 3), np.nan), good.moving_cloud, good.manual_before, good.manual_after),
        r"\(N, 3\)": PoseSample(np.zeros((POINTS, 2)), good.moving_cloud, good.manual_before, good.manual_after),
        "at least": PoseSample(np.zeros((2, 3)), good.moving_cloud, good.manual_before, good.manual_after),
        "uint8 image": PoseSample(good.fixed_cloud, good.moving_cloud, np.zeros((8, 8)), good.manual_after),
        "no image": PoseSample(good.fixed_cloud, good.moving_cloud, None, good.manual_after),
        "pose_bins": PoseSample(
            good.fixed_cloud, good.moving_cloud, good.manual_before, good.manual_after, "", [300] * 9
        ),
    }
    for message, sample in cases.items():
        with pytest.raises(ValueError, match=message):
            processor([sample])


def test_a_bad_backbone_config_is_refused():
    config = bb.tiny_backbone_config()
    config.text_config.rope_parameters["mrope_section"] = [2, 2, 2]
    with pytest.raises(ValueError, match="mrope_section"):
        bb.check_backbone_config(config)


def test_manual_size_must_fit_the_patch_grid():
    with pytest.raises(ValueError, match="multiple of"):
        bb.image_processor(50, bb.tiny_backbone_config())


def test_samples_of_the_bundled_tokenizer_are_the_real_qwen3_vocabulary():
    tokenizer = bb.load_tokenizer()
    assert len(tokenizer) == 151_669
    assert tokenizer.convert_tokens_to_ids(["<|image_pad|>", "<|vision_start|>", "<|im_start|>"]) == [
        151655,
        151652,
        151644,
    ]
    assert Path(bb.bundled_tokenizer_dir()).name == "tokenizer_files"


def test_gradient_checkpointing_gives_the_same_loss_and_gradients():
    model, processor = build_assemlm(tiny_params())
    distinct_pose_rows(model)
    batch = processor(samples(2))
    model.train()

    def loss_and_grads():
        model.zero_grad()
        loss = model(**batch).loss
        loss.backward()
        return loss.detach(), {n: p.grad.clone() for n, p in model.vlm.named_parameters() if p.grad is not None}

    plain_loss, plain = loss_and_grads()
    model.vlm.gradient_checkpointing_enable()
    ckpt_loss, ckpt = loss_and_grads()
    torch.testing.assert_close(ckpt_loss, plain_loss)
    assert plain.keys() == ckpt.keys()
    for name in plain:
        torch.testing.assert_close(ckpt[name], plain[name], rtol=1e-4, atol=1e-6, msg=name)
