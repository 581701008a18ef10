"""AssemLM (DESIGN 5): Qwen3-VL with point tokens and 201 pose tokens, as a transformers model.

:class:`AssemLMForPosePrediction` wraps a ``Qwen3VLForConditionalGeneration`` (``self.vlm``)
and adds the point encoder (``self.point_encoder``: VN-DGCNN, or DGCNN for the "w/o
equivariant" ablation) and two projectors. For a batch from
:class:`~assemlm.model.processor.AssemLMProcessor`:

1. the text embeddings of ``input_ids``;
2. the manuals (``pixel_values``) through the vision tower, scattered at the
   ``<|image_pad|>`` placeholders; their DeepStack features go into the first text layers
   (off with ``use_deepstack = False``);
3. ``C = G_fixed @ F_moving`` and ``F_fixed`` of the two clouds, projected to
   ``tokens_per_cloud`` embeddings each, scattered at the ``<pointcloud>`` placeholders
   (Part A's run gets C, Part B's F_fixed);
4. M-RoPE ``position_ids`` from ``get_rope_index`` (images take 2-D positions, text and
   point tokens 1-D ones; without them the logits are wrong, DESIGN 5);
5. the text model on the embeddings, then ``lm_head`` only where needed (the 9 pose
   positions for the loss, the last position for decoding).

``save_pretrained`` / ``from_pretrained`` are transformers' (config.json with the Qwen3-VL
config nested, model.safetensors); the tokenizer and image-processor settings are saved
beside them by :meth:`AssemLMProcessor.save_pretrained` (see :mod:`assemlm.model.factory`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from transformers import PreTrainedConfig, PreTrainedModel, Qwen3VLConfig, Qwen3VLForConditionalGeneration
from transformers.cache_utils import Cache
from transformers.utils import ModelOutput

from assemlm.model.encoders import EncoderConfig, build_encoder, correlation, encode_pair
from assemlm.model.processor import IGNORE_INDEX


class AssemLMConfig(PreTrainedConfig):
    """AssemLM's settings: the nested Qwen3-VL config, the point encoder's
    (:class:`~assemlm.model.encoders.EncoderConfig` as a dict), the point tokens, the ablation
    switches, and the token ids the model needs without a tokenizer."""

    model_type = "assemlm"
    sub_configs_defaults = {"vlm_config": Qwen3VLConfig}

    vlm_config: dict | PreTrainedConfig | None = None
    encoder_config: dict | None = None
    tokens_per_cloud: int = 8
    manual_size: int = 64
    use_manual: bool = True
    use_instruction: bool = True
    use_deepstack: bool = True
    translation_range: float = 1.0
    pointcloud_token_id: int | None = None
    pose_token_ids: list[int] | None = None
    im_end_token_id: int | None = None
    pad_token_id: int | None = None

    def encoder(self) -> EncoderConfig:
        return EncoderConfig.model_validate(self.encoder_config or {})

    def validate_layout(self) -> None:
        """``ValueError`` unless the encoder width splits into ``tokens_per_cloud`` groups
        and every token id is set."""
        width = self.encoder().width
        if self.tokens_per_cloud < 1 or width % self.tokens_per_cloud:
            raise ValueError(f"encoder width {width} is not a multiple of tokens_per_cloud {self.tokens_per_cloud}")
        missing = [
            k
            for k in ("pointcloud_token_id", "pose_token_ids", "im_end_token_id", "pad_token_id")
            if getattr(self, k) is None
        ]
        if missing:
            raise ValueError(f"AssemLMConfig lacks {missing} (build it with assemlm.model.factory)")


@dataclass
class AssemLMOutput(ModelOutput):
    """``loss``: mean cross-entropy over the pose positions (with ``labels``);
    ``logits``: ``(B, K, vocab)`` at the last ``K`` positions asked for (decoding) or
    ``(n_pose_positions, vocab)`` at the positions that predict a label (training);
    ``past_key_values``: the KV cache; ``position_ids``: the M-RoPE ids used."""

    loss: torch.Tensor | None = None
    logits: torch.Tensor | None = None
    past_key_values: Cache | None = None
    position_ids: torch.Tensor | None = None


class PointProjector(nn.Module):
    """``(B, f, 3)`` features -> ``(B, T, hidden)`` tokens: the ``f`` channels in ``T`` groups of
    ``f / T``, each group's ``3 f / T`` numbers layer-normed and through a shared two-layer MLP,
    plus a learned embedding per token index (so the groups stay distinguishable)."""

    def __init__(self, width: int, tokens: int, hidden: int) -> None:
        super().__init__()
        self.tokens = tokens
        group = 3 * width // tokens
        self.norm = nn.LayerNorm(group)
        self.mlp = nn.Sequential(nn.Linear(group, hidden), nn.GELU(), nn.Linear(hidden, hidden))
        self.index = nn.Parameter(torch.zeros(tokens, hidden))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        groups = features.reshape(len(features), self.tokens, -1)
        return self.mlp(self.norm(groups)) + self.index


class AssemLMPreTrainedModel(PreTrainedModel):
    config: AssemLMConfig
    config_class = AssemLMConfig
    base_model_prefix = "assemlm"
    main_input_name = "input_ids"
    supports_gradient_checkpointing = True
    _supports_sdpa = True
    _no_split_modules = ["Qwen3VLTextDecoderLayer", "Qwen3VLVisionBlock"]

    def _init_weights(self, module: nn.Module) -> None:
        """The point encoder and the projectors keep the init of their constructors (the
        VN layers have their own); the Qwen3-VL sub-model initializes itself."""


class AssemLMForPosePrediction(AssemLMPreTrainedModel):
    """See the module docstring. ``vlm``: an already built Qwen3-VL to wrap (the factory
    passes a pretrained one); ``None`` builds one from ``config.vlm_config``."""

    def __init__(self, config: AssemLMConfig, vlm: Qwen3VLForConditionalGeneration | None = None) -> None:
        super().__init__(config)
        config.validate_layout()
        self.vlm = vlm if vlm is not None else Qwen3VLForConditionalGeneration(config.vlm_config)
        encoder = config.encoder()
        hidden = config.vlm_config.text_config.hidden_size
        self.point_encoder = build_encoder(encoder)
        self.moving_projector = PointProjector(encoder.width, config.tokens_per_cloud, hidden)
        self.fixed_projector = PointProjector(encoder.width, config.tokens_per_cloud, hidden)
        self.post_init()
        # The wrapped model's config may come without the attention implementation chosen for
        # this one (it is resolved per model at construction): use the same everywhere.
        self.vlm.set_attn_implementation(self.config._attn_implementation)

    # ------------------------------------------------------------------ pieces
    @property
    def pose_ids(self) -> torch.Tensor:
        """``(201,)`` token ids of the pose bins, on the model's device (from the config: a
        non-persistent buffer would be left uninitialized by a meta-device ``from_pretrained``)."""
        return torch.tensor(self.config.pose_token_ids, dtype=torch.long, device=self.device)

    @property
    def language_model(self) -> nn.Module:
        return self.vlm.model.language_model

    def get_input_embeddings(self) -> nn.Module:
        return self.vlm.get_input_embeddings()

    def point_tokens(self, fixed_cloud: torch.Tensor, moving_cloud: torch.Tensor) -> torch.Tensor:
        """``(B, 2 T, hidden)``: Part A's tokens (from ``C``), then Part B's (from ``F_fixed``)."""
        F_f, G_f, F_m, _ = encode_pair(self.point_encoder, fixed_cloud, moving_cloud)
        C = correlation(G_f, F_m)
        return torch.cat([self.moving_projector(C), self.fixed_projector(F_f)], dim=1)

    def embed(
        self,
        input_ids: torch.Tensor,
        attention_mask: torch.Tensor,
        fixed_cloud: torch.Tensor | None,
        moving_cloud: torch.Tensor | None,
        pixel_values: torch.Tensor | None = None,
        image_grid_thw: torch.Tensor | None = None,
        mm_token_type_ids: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, list[torch.Tensor] | None]:
        """``inputs_embeds (B, L, hidden)``, M-RoPE ``position_ids (3, B, L)``, and the visual
        mask and DeepStack features for the text model (``None`` without manuals/DeepStack).
        Without clouds (``None``) the input must have no point placeholders: the plain
        Qwen3-VL text+image path, which the tests compare with the backbone's own."""
        embeds = self.get_input_embeddings()(input_ids)
        visual_mask = deepstack = None
        if pixel_values is not None:
            vision = self.vlm.model.get_image_features(pixel_values, image_grid_thw, return_dict=True)
            image_embeds = torch.cat(vision.pooler_output).to(embeds.dtype)
            image_mask = input_ids == self.config.vlm_config.image_token_id
            if int(image_mask.sum()) != len(image_embeds):
                raise ValueError(f"{int(image_mask.sum())} image placeholders for {len(image_embeds)} image features")
            embeds = embeds.masked_scatter(image_mask[..., None], image_embeds)
            if self.config.use_deepstack:
                visual_mask = image_mask
                deepstack = [torch.cat(feature) for feature in vision.deepstack_features]
        cloud_mask = input_ids == self.config.pointcloud_token_id
        expected = 0 if fixed_cloud is None else 2 * self.config.tokens_per_cloud
        per_row = cloud_mask.sum(dim=1)
        if not bool((per_row == expected).all()):
            raise ValueError(f"each row needs {expected} <pointcloud> placeholders, got {per_row.tolist()}")
        if fixed_cloud is not None:
            points = self.point_tokens(fixed_cloud, moving_cloud).to(embeds.dtype)
            embeds = embeds.masked_scatter(cloud_mask[..., None], points)
        if mm_token_type_ids is None:
            mm_token_type_ids = (input_ids == self.config.vlm_config.image_token_id).long()
        position_ids, _ = self.vlm.model.get_rope_index(
            input_ids,
            mm_token_type_ids=mm_token_type_ids,
            image_grid_thw=image_grid_thw,
            attention_mask=attention_mask,
        )
        return embeds, position_ids, visual_mask, deepstack

    def pose_logits(self, hidden: torch.Tensor) -> torch.Tensor:
        """``lm_head`` on ``hidden (..., hidden)``."""
        return self.vlm.lm_head(hidden)

    # ------------------------------------------------------------------ forward
    def forward(
        self,
        input_ids: torch.Tensor,
        attention_mask: torch.Tensor,
        fixed_cloud: torch.Tensor,
        moving_cloud: torch.Tensor,
        pixel_values: torch.Tensor | None = None,
        image_grid_thw: torch.Tensor | None = None,
        mm_token_type_ids: torch.Tensor | None = None,
        labels: torch.Tensor | None = None,
        use_cache: bool = False,
        logits_to_keep: int = 1,
        **_: Any,
    ) -> AssemLMOutput:
        """With ``labels``: the loss and the logits at the positions that predict a label
        (cross-entropy there only; every other label is -100). Without: the logits of the
        last ``logits_to_keep`` positions (and the KV cache with ``use_cache``)."""
        embeds, position_ids, visual_mask, deepstack = self.embed(
            input_ids, attention_mask, fixed_cloud, moving_cloud, pixel_values, image_grid_thw, mm_token_type_ids
        )
        out = self.language_model(
            inputs_embeds=embeds,
            attention_mask=attention_mask,
            position_ids=position_ids,
            use_cache=use_cache,
            visual_pos_masks=visual_mask,
            deepstack_visual_embeds=deepstack,
        )
        hidden = out.last_hidden_state
        if labels is None:
            return AssemLMOutput(
                logits=self.pose_logits(hidden[:, -logits_to_keep:]),
                past_key_values=out.past_key_values,
                position_ids=position_ids,
            )
        targets = labels[:, 1:]
        where = targets != IGNORE_INDEX
        logits = self.pose_logits(hidden[:, :-1][where])
        loss = F.cross_entropy(logits.float(), targets[where])
        return AssemLMOutput(loss=loss, logits=logits, position_ids=position_ids)

    def step(
        self, token_ids: torch.Tensor, positions: torch.Tensor, attention_mask: torch.Tensor, past_key_values: Cache
    ) -> tuple[torch.Tensor, Cache]:
        """One decoding step with the KV cache: ``token_ids (B,)`` at text positions
        ``positions (B,)`` -> next-token logits ``(B, vocab)``."""
        embeds = self.get_input_embeddings()(token_ids[:, None])
        position_ids = positions.view(1, -1, 1).expand(3, -1, 1)
        out = self.language_model(
            inputs_embeds=embeds,
            attention_mask=attention_mask,
            position_ids=position_ids,
            past_key_values=past_key_values,
            use_cache=True,
        )
        return self.pose_logits(out.last_hidden_state[:, -1]), out.past_key_values
