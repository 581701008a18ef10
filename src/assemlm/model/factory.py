"""Building, saving and loading AssemLM with its processor (DESIGN 4, 5).

- :func:`build_assemlm` makes a fresh model from a backbone spec (``tiny``, a local Qwen3-VL
  directory or a hub id) and an encoder (the warm-up stage's ``encoder/`` directory, or a
  random one for the "w/o warm-up" ablation): the Qwen tokenizer gets the pose and
  point-cloud tokens, whose input embeddings (and output rows where not tied) start at the
  mean of the original vocabulary's embeddings.
- :func:`save_assemlm` / :func:`load_assemlm`: one directory with the model
  (``config.json`` + ``model.safetensors``, transformers' ``save_pretrained``), the tokenizer
  files and ``preprocessor_config.json``; loading it needs nothing else.
- :func:`save_backbone` writes a Qwen3-VL directory (config, weights, tokenizer, image
  processor) exactly as a hub checkpoint is laid out, so the tiny backbone exercises the
  same ``from_pretrained`` path as Qwen3-VL-2B-Instruct.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from transformers import PreTrainedTokenizerBase, Qwen3VLForConditionalGeneration

from assemlm.geometry.tokenizer import POINTCLOUD_TOKEN, POSE_TOKENS
from assemlm.model import backbone as bb
from assemlm.model.assemlm import AssemLMConfig, AssemLMForPosePrediction
from assemlm.model.encoders import EncoderConfig, encoder_from_pretrained
from assemlm.model.processor import (
    IM_END_TOKEN,
    PAD_TOKEN,
    AssemLMProcessor,
    add_special_tokens,
)

#: What the model directory must hold besides transformers' files.
PROCESSOR_FILES = ("preprocessor_config.json", *bb.TOKENIZER_FILES)


def load_vlm(spec: str, seed: int = 0) -> Qwen3VLForConditionalGeneration:
    """``tiny``: a random small Qwen3-VL (``seed``); else ``from_pretrained(spec)`` in
    float32 (a directory that is not a Qwen3-VL checkpoint is a ``ValueError`` naming it)."""
    if spec == "tiny":
        config = bb.tiny_backbone_config()
        bb.check_backbone_config(config)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            return Qwen3VLForConditionalGeneration(config)
    path = Path(spec)
    if path.exists() and not (path / "config.json").is_file():
        raise ValueError(f"{path}: not a Qwen3-VL checkpoint directory (no config.json)")
    try:
        vlm = Qwen3VLForConditionalGeneration.from_pretrained(spec, dtype=torch.float32)
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{spec}: cannot load a Qwen3-VL backbone: {exc}") from None
    bb.check_backbone_config(vlm.config)
    return vlm


def init_new_embeddings(
    vlm: Qwen3VLForConditionalGeneration, tokenizer: PreTrainedTokenizerBase, original_size: int
) -> None:
    """Grow the embedding to the tokenizer if needed and set rows ``original_size..`` (the new
    tokens) to the mean of rows ``0..original_size`` (input embedding; the output rows too
    where the head is not tied to it)."""
    if len(tokenizer) > vlm.get_input_embeddings().num_embeddings:
        vlm.resize_token_embeddings(len(tokenizer), mean_resizing=False)
    new = slice(original_size, len(tokenizer))
    with torch.no_grad():
        for weight in {id(w): w for w in (vlm.get_input_embeddings().weight, vlm.lm_head.weight)}.values():
            weight[new] = weight[:original_size].mean(dim=0)


def build_processor(tokenizer: PreTrainedTokenizerBase, config: AssemLMConfig) -> AssemLMProcessor:
    encoder = config.encoder()
    return AssemLMProcessor(
        tokenizer,
        bb.image_processor(config.manual_size, config.vlm_config),
        config.tokens_per_cloud,
        use_manual=config.use_manual,
        use_instruction=config.use_instruction,
        min_points=encoder.knn + (0 if encoder.self_loop else 1),
    )


def build_assemlm(
    params: Any,
    encoder_dir: str | Path | None = None,
    seed: int | None = None,
) -> tuple[AssemLMForPosePrediction, AssemLMProcessor]:
    """A fresh AssemLM for ``params`` (``model.*``, ``bench.manual_size``,
    ``pose.translation_range``). ``encoder_dir``: a saved encoder whose weights (and
    config) the point encoder takes; ``None``: a random encoder from ``params.model``."""
    model_params = params.model
    seed = params.seed if seed is None else seed
    vlm = load_vlm(model_params.backbone, seed)
    source = None if model_params.backbone == "tiny" else model_params.backbone
    tokenizer = bb.load_tokenizer(source)
    original_size = len(tokenizer)
    add_special_tokens(tokenizer)
    init_new_embeddings(vlm, tokenizer, original_size)
    encoder = encoder_from_pretrained(encoder_dir) if encoder_dir is not None else None
    encoder_config = encoder.config if encoder is not None else EncoderConfig.from_params(params)
    ids = tokenizer.convert_tokens_to_ids
    config = AssemLMConfig(
        vlm_config=vlm.config,
        encoder_config=encoder_config.model_dump(mode="json"),
        tokens_per_cloud=model_params.tokens_per_cloud,
        manual_size=params.bench.manual_size,
        use_manual=model_params.use_manual,
        use_instruction=model_params.use_instruction,
        use_deepstack=model_params.use_deepstack,
        translation_range=params.pose.translation_range,
        pointcloud_token_id=ids(POINTCLOUD_TOKEN),
        pose_token_ids=ids(list(POSE_TOKENS)),
        im_end_token_id=ids(IM_END_TOKEN),
        pad_token_id=ids(PAD_TOKEN),
    )
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = AssemLMForPosePrediction(config, vlm=vlm)
    if encoder is not None:
        model.point_encoder.load_state_dict(encoder.state_dict())
    return model, build_processor(tokenizer, config)


def paper_size_model(params: Any) -> AssemLMForPosePrediction:
    """AssemLM at ``params``' sizes (``model.*``, ``bench.manual_size``) on Qwen3-VL-2B's
    architecture (:func:`~assemlm.model.backbone.paper_backbone_config`), built on the meta
    device: no weights, no memory; for parameter counts and memory estimates."""
    tokenizer = bb.load_tokenizer(None)
    add_special_tokens(tokenizer)
    ids = tokenizer.convert_tokens_to_ids
    config = AssemLMConfig(
        vlm_config=bb.paper_backbone_config(),
        encoder_config=EncoderConfig.from_params(params).model_dump(mode="json"),
        tokens_per_cloud=params.model.tokens_per_cloud,
        manual_size=params.bench.manual_size,
        pointcloud_token_id=ids(POINTCLOUD_TOKEN),
        pose_token_ids=ids(list(POSE_TOKENS)),
        im_end_token_id=ids(IM_END_TOKEN),
        pad_token_id=ids(PAD_TOKEN),
    )
    with torch.device("meta"):
        return AssemLMForPosePrediction(config)


def save_assemlm(model: AssemLMForPosePrediction, processor: AssemLMProcessor, directory: str | Path) -> Path:
    """Model, tokenizer and image-processor settings into ``directory``."""
    directory = Path(directory)
    model.save_pretrained(directory)
    processor.tokenizer.save_pretrained(directory)
    processor.image_processor.save_pretrained(directory)
    return directory


def _check_weights(path: Path) -> None:
    """``ValueError`` naming ``path`` when its safetensors header is broken or promises more
    bytes than the file holds (a torn copy)."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(path, framework="pt") as weights:
            weights.keys()
    except (SafetensorError, OSError) as exc:
        raise ValueError(f"{path}: unreadable weights ({exc})") from None


def load_assemlm(
    directory: str | Path,
    device: str | torch.device = "cpu",
) -> tuple[AssemLMForPosePrediction, AssemLMProcessor]:
    """What :func:`save_assemlm` wrote, in eval mode on ``device``; a missing or broken
    directory is a ``ValueError`` naming the path and the problem."""
    directory = Path(directory)
    missing = [n for n in ("config.json", "model.safetensors", *PROCESSOR_FILES) if not (directory / n).is_file()]
    if missing:
        raise ValueError(f"{directory}: not an AssemLM checkpoint (missing {', '.join(missing)})")
    _check_weights(directory / "model.safetensors")
    try:
        model = AssemLMForPosePrediction.from_pretrained(directory, dtype=torch.float32)
    except Exception as exc:  # transformers raises many kinds for torn or mismatched files
        raise ValueError(f"{directory}: cannot load the AssemLM model: {exc}") from None
    tokenizer = bb.load_tokenizer(directory)
    return model.to(device).eval(), build_processor(tokenizer, model.config)


def save_backbone(
    vlm: Qwen3VLForConditionalGeneration,
    tokenizer: PreTrainedTokenizerBase,
    directory: str | Path,
    manual_size: int = 64,
) -> Path:
    """A Qwen3-VL checkpoint directory laid out as on the hub (``config.json``,
    ``model.safetensors``, tokenizer files, ``preprocessor_config.json``)."""
    directory = Path(directory)
    vlm.save_pretrained(directory)
    tokenizer.save_pretrained(directory)
    bb.image_processor(manual_size, vlm.config).save_pretrained(directory)
    return directory
