"""Decoding AssemLM's answer into a pose (DESIGN 4): greedy over a KV cache.

- ``constrained`` (default): :class:`PoseTokenConstraint` (a transformers ``LogitsProcessor``)
  keeps only the 201 pose tokens, and exactly 9 tokens are generated, so every answer
  parses.
- ``free``: plain greedy for up to 10 tokens (9 pose tokens and ``<|im_end|>``); an answer
  whose first 9 tokens are not all pose tokens is a parse failure (counted, and given the
  identity pose so metrics still see it).
- Expected-value decoding (an option, next to argmax): each of the 9 values is the
  softmax-weighted mean bin of the pose-token logits at its position (the greedy token is
  still what is fed back).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from transformers import LogitsProcessor

from assemlm.geometry.tokenizer import NUM_POSE_BINS, POSE_LENGTH, PoseTokenizer

DECODING_MODES = ("constrained", "free")
IDENTITY_POSE9 = np.array([0.0, 0, 0, 1, 0, 0, 0, 1, 0])


class PoseTokenConstraint(LogitsProcessor):
    """Scores ``(B, vocab)`` -> the same with every token but the pose tokens at ``-inf``."""

    def __init__(self, pose_token_ids: torch.Tensor | list[int]) -> None:
        self.pose_token_ids = torch.as_tensor(pose_token_ids, dtype=torch.long)

    def __call__(self, input_ids: torch.Tensor | None, scores: torch.Tensor) -> torch.Tensor:
        allowed = torch.zeros(scores.shape[-1], dtype=torch.bool, device=scores.device)
        allowed[self.pose_token_ids.to(scores.device)] = True
        return scores.masked_fill(~allowed, float("-inf"))


@dataclass
class DecodedPoses:
    """``tokens``: ``(B, steps)`` generated ids; ``bins``: ``(B, 9)`` argmax bins (-1 where
    the answer did not parse); ``expected_bins``: ``(B, 9)`` softmax-weighted mean bins;
    ``parsed``: ``(B,)`` bool."""

    tokens: np.ndarray
    bins: np.ndarray
    expected_bins: np.ndarray
    parsed: np.ndarray

    def pose9(self, tokenizer: PoseTokenizer, expected_value: bool = False) -> np.ndarray:
        """``(B, 9)`` poses (canonical units); the identity pose where nothing parsed."""
        if expected_value:
            values = self.expected_bins / (NUM_POSE_BINS // 2) - 1
            poses = values * np.array([tokenizer.translation_range] * 3 + [1.0] * 6)
        else:
            poses = tokenizer.decode(np.where(self.bins >= 0, self.bins, 0))
        return np.where(self.parsed[:, None], poses, IDENTITY_POSE9)


@torch.no_grad()
def decode_poses(model: Any, batch: dict[str, torch.Tensor], mode: str = "constrained") -> DecodedPoses:
    """Greedy decoding of a prompt batch (from the processor, without labels) with the KV
    cache; ``mode`` is ``constrained`` or ``free`` (see the module docstring)."""
    if mode not in DECODING_MODES:
        raise ValueError(f"unknown decoding mode {mode!r}; allowed: {list(DECODING_MODES)}")
    pose_ids = model.pose_ids
    constraint = PoseTokenConstraint(pose_ids) if mode == "constrained" else None
    steps = POSE_LENGTH if mode == "constrained" else POSE_LENGTH + 1
    inputs = {k: v for k, v in batch.items() if k != "labels"}
    out = model(**inputs, use_cache=True, logits_to_keep=1)
    logits, cache = out.logits[:, -1].float(), out.past_key_values
    next_position = out.position_ids.amax(dim=(0, 2)) + 1
    attention = inputs["attention_mask"]
    tokens, expected = [], []
    for k in range(steps):
        pose_probs = torch.softmax(logits[:, pose_ids], dim=-1)
        expected.append(pose_probs @ torch.arange(NUM_POSE_BINS, dtype=pose_probs.dtype, device=logits.device))
        scores = constraint(None, logits) if constraint is not None else logits
        token = scores.argmax(dim=-1)
        tokens.append(token)
        if k + 1 < steps:
            attention = torch.cat([attention, attention.new_ones(len(attention), 1)], dim=1)
            logits, cache = model.step(token, next_position + k, attention, cache)
            logits = logits.float()
    tokens_np = torch.stack(tokens, dim=1).cpu().numpy()
    lookup = {int(t): b for b, t in enumerate(pose_ids.tolist())}
    bins = np.vectorize(lambda t: lookup.get(int(t), -1), otypes=[np.int64])(tokens_np[:, :POSE_LENGTH])
    parsed = (bins >= 0).all(axis=1)
    return DecodedPoses(
        tokens=tokens_np,
        bins=np.where(parsed[:, None], bins, -1),
        expected_bins=torch.stack(expected[:POSE_LENGTH], dim=1).cpu().numpy().astype(np.float64),
        parsed=parsed,
    )


class SamplePredictions(NamedTuple):
    """``pose9 (B, 9)`` (canonical units; the identity pose where nothing parsed), ``parsed
    (B,)`` bool, ``bins (B, 9)`` argmax bins (-1 where nothing parsed)."""

    pose9: np.ndarray
    parsed: np.ndarray
    bins: np.ndarray


def predict_samples(
    model: Any,
    processor: Any,
    samples: list[Any],
    mode: str = "constrained",
    expected_value: bool = False,
    translation_range: float = 1.0,
    batch_size: int = 16,
) -> SamplePredictions:
    """Decode :class:`~assemlm.model.processor.PoseSample` s in batches of ``batch_size`` (the
    samples of one batch must have equal cloud sizes)."""
    tokenizer = PoseTokenizer(translation_range)
    device = next(model.parameters()).device
    poses, parsed, bins = [], [], []
    for start in range(0, len(samples), batch_size):
        batch = processor(samples[start : start + batch_size], train=False)
        decoded = decode_poses(model, {k: v.to(device) for k, v in batch.items()}, mode)
        poses.append(decoded.pose9(tokenizer, expected_value))
        parsed.append(decoded.parsed)
        bins.append(decoded.bins)
    if not poses:
        return SamplePredictions(
            np.zeros((0, POSE_LENGTH)), np.zeros(0, dtype=bool), np.zeros((0, POSE_LENGTH), dtype=np.int64)
        )
    return SamplePredictions(np.concatenate(poses), np.concatenate(parsed), np.concatenate(bins))
