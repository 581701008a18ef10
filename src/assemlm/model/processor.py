"""AssemLM's processor: the prompt, the two manual images and the pose answer as model inputs.

One sample becomes (DESIGN 4, 5) the Qwen chat turn

    <|im_start|>user
    [<|vision_start|> <|image_pad|> x n <|vision_end|>] x 2        (before, after; use_manual)
    The two images show the assembly before and after this step.    (use_manual)
    Instruction: ...                                                 (use_instruction)
    Part A (the part to move): <PC_START> <pointcloud> x T <PC_END>
    Part B (the fixed assembly): <PC_START> <pointcloud> x T <PC_END>
    ... Only output the list.<|im_end|>
    <|im_start|>assistant
    <assemble_pose_b0> ... <assemble_pose_b8><|im_end|>             (training only)

built from token ids directly (the placeholder runs are never re-tokenized). Part A's
``T = tokens_per_cloud`` placeholders receive the projected correlation ``C`` (it lives in
the moving cloud's frame), Part B's the projected ``F_fixed``. Batches are left-padded, so
the prompt of every row ends at the last position (generation appends there). Labels are
-100 everywhere except the 9 pose tokens.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from PIL import Image
from transformers import PreTrainedTokenizerBase

from assemlm.geometry.tokenizer import (
    NUM_POSE_BINS,
    PC_END_TOKEN,
    PC_START_TOKEN,
    POINTCLOUD_TOKEN,
    POSE_LENGTH,
    POSE_TOKENS,
    SPECIAL_TOKENS,
)

IGNORE_INDEX = -100
#: The largest coordinate a cloud may hold, canonical units. The canonical frame scales the
#: assembled object to about 1 unit (DESIGN 2) and the pose tokens cover translations of
#: ``pose.translation_range`` units: a cloud 100 times larger is in other units (millimetres,
#: say) or broken, and its pose would only clamp to the token range.
MAX_COORDINATE = 100.0
IMAGE_PAD_TOKEN = "<|image_pad|>"
VISION_START_TOKEN = "<|vision_start|>"
VISION_END_TOKEN = "<|vision_end|>"
IM_START_TOKEN = "<|im_start|>"
IM_END_TOKEN = "<|im_end|>"
PAD_TOKEN = "<|endoftext|>"

MANUAL_SENTENCE = "The two images are the assembly manual: the assembly before and after this step."
TASK_SENTENCE = (
    "Predict the pose that assembles Part A onto Part B, in Part B's frame, as a list of 9 pose "
    "tokens: the translation, then the first two columns of the rotation. Only output the list."
)


def add_special_tokens(tokenizer: PreTrainedTokenizerBase) -> int:
    """Add the pose and point-cloud tokens (DESIGN 4) as special tokens, in their fixed
    order; returns how many were new (0 for a tokenizer that already has them)."""
    return tokenizer.add_tokens(list(SPECIAL_TOKENS), special_tokens=True)


@dataclass
class PoseSample:
    """One input. Clouds ``(N, 3)`` float (canonical units, their input frames); images
    ``(H, W, 3)`` uint8 arrays or PIL images (ignored without ``use_manual``); ``pose_bins``
    ``(9,)`` ints in ``0..200`` for training, ``None`` to predict."""

    fixed_cloud: Any
    moving_cloud: Any
    manual_before: Any = None
    manual_after: Any = None
    instruction: str = ""
    pose_bins: Any = None


def as_pil(image: Any, what: str) -> Image.Image:
    """A PIL RGB image from a PIL image or an ``(H, W, 3)`` / ``(H, W)`` uint8 array/tensor."""
    if isinstance(image, Image.Image):
        return image.convert("RGB")
    if image is None:
        raise ValueError(f"{what}: no image (the model uses manuals; pass one or turn use_manual off)")
    array = image.numpy() if isinstance(image, torch.Tensor) else np.asarray(image)
    if array.ndim == 2:
        array = np.repeat(array[:, :, None], 3, axis=2)
    if array.ndim != 3 or array.shape[2] not in (3, 4) or array.dtype != np.uint8:
        raise ValueError(f"{what}: expected an (H, W, 3) uint8 image, got {array.dtype} {array.shape}")
    return Image.fromarray(array[:, :, :3])


def as_cloud(points: Any, what: str, min_points: int) -> torch.Tensor:
    """``(N, 3)`` float32 tensor; ``ValueError`` for a wrong shape, too few points,
    non-finite values or coordinates beyond :data:`MAX_COORDINATE`."""
    array = points.detach().cpu().numpy() if isinstance(points, torch.Tensor) else np.asarray(points)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{what}: expected an (N, 3) point cloud, got shape {array.shape}")
    if len(array) < min_points:
        raise ValueError(f"{what}: {len(array)} points; the encoder needs at least {min_points}")
    if not np.isfinite(array).all():
        raise ValueError(f"{what}: {int((~np.isfinite(array)).any(axis=1).sum())} points are NaN or infinite")
    if (largest := float(np.abs(array).max(initial=0.0))) > MAX_COORDINATE:
        raise ValueError(
            f"{what}: implausible scale: a coordinate of {largest:.3g} canonical units, more than "
            f"{MAX_COORDINATE:g} (the canonical frame spans about 1 unit: rescale the cloud)"
        )
    return torch.as_tensor(array, dtype=torch.float32)


class AssemLMProcessor:
    """Turns :class:`PoseSample` s into a model batch (see the module docstring).

    ``tokenizer`` must already hold :data:`SPECIAL_TOKENS` (:func:`add_special_tokens`);
    ``image_processor`` is a Qwen2-VL style processor (``merge_size`` as in the vision
    tower); ``min_points`` is the fewest points a cloud may have (``knn + 1``).
    """

    def __init__(
        self,
        tokenizer: PreTrainedTokenizerBase,
        image_processor: Any,
        tokens_per_cloud: int,
        use_manual: bool = True,
        use_instruction: bool = True,
        min_points: int = 2,
    ) -> None:
        vocab = tokenizer.get_vocab()
        missing = [t for t in SPECIAL_TOKENS if t not in vocab]
        if missing:
            raise ValueError(f"the tokenizer lacks {len(missing)} AssemLM special tokens (first: {missing[0]})")
        self.tokenizer = tokenizer
        self.image_processor = image_processor
        self.tokens_per_cloud = int(tokens_per_cloud)
        self.use_manual = use_manual
        self.use_instruction = use_instruction
        self.min_points = min_points
        ids = tokenizer.convert_tokens_to_ids
        self.pose_token_ids = torch.tensor(ids(list(POSE_TOKENS)), dtype=torch.long)
        self.pointcloud_id = ids(POINTCLOUD_TOKEN)
        self.image_pad_id = ids(IMAGE_PAD_TOKEN)
        self.im_end_id = ids(IM_END_TOKEN)
        self.pad_id = ids(PAD_TOKEN)
        self._vision_start, self._vision_end = ids(VISION_START_TOKEN), ids(VISION_END_TOKEN)
        self._pc_start, self._pc_end = ids(PC_START_TOKEN), ids(PC_END_TOKEN)

    # ------------------------------------------------------------------ pieces
    def _text(self, text: str) -> list[int]:
        return self.tokenizer.encode(text, add_special_tokens=False)

    def _cloud_block(self, label: str) -> list[int]:
        return [*self._text(label), self._pc_start, *[self.pointcloud_id] * self.tokens_per_cloud, self._pc_end]

    def prompt_ids(self, instruction: str, image_tokens: Sequence[int] = ()) -> list[int]:
        """The user turn and the assistant header; ``image_tokens``: visual tokens per image."""
        ids = [*self._text(IM_START_TOKEN + "user\n")]
        for n in image_tokens:
            ids += [self._vision_start, *[self.image_pad_id] * n, self._vision_end]
        lines = []
        if self.use_manual:
            lines.append(MANUAL_SENTENCE)
        if self.use_instruction:
            lines.append(f"Instruction: {instruction.strip()}")
        ids += self._text("\n".join(lines) + ("\n" if lines else ""))
        ids += self._cloud_block("Part A (the part to move): ") + self._text("\n")
        ids += self._cloud_block("Part B (the fixed assembly): ") + self._text("\n")
        ids += self._text(TASK_SENTENCE + IM_END_TOKEN + "\n" + IM_START_TOKEN + "assistant\n")
        return ids

    def answer_ids(self, pose_bins: Any) -> list[int]:
        bins = np.asarray(pose_bins.detach().cpu() if isinstance(pose_bins, torch.Tensor) else pose_bins)
        if bins.shape != (POSE_LENGTH,) or bins.min() < 0 or bins.max() >= NUM_POSE_BINS:
            raise ValueError(f"pose_bins must be {POSE_LENGTH} ints in 0..{NUM_POSE_BINS - 1}, got {bins.tolist()}")
        return [*self.pose_token_ids[bins.astype(np.int64)].tolist(), self.im_end_id]

    # ------------------------------------------------------------------ batch
    def __call__(self, samples: Sequence[PoseSample], train: bool | None = None) -> dict[str, torch.Tensor]:
        """A left-padded batch: ``input_ids``, ``attention_mask``, ``mm_token_type_ids`` (1 at
        image placeholders), ``fixed_cloud``/``moving_cloud`` ``(B, N, 3)``, with manuals
        ``pixel_values``/``image_grid_thw``, and with answers (``train``; default: when every
        sample has ``pose_bins``) ``labels``."""
        if not samples:
            raise ValueError("no samples")
        train = all(s.pose_bins is not None for s in samples) if train is None else train
        image_tokens: list[list[int]] = [[] for _ in samples]
        batch: dict[str, torch.Tensor] = {}
        if self.use_manual:
            images = [
                as_pil(img, f"sample {i}: manual {state}")
                for i, s in enumerate(samples)
                for state, img in (("before", s.manual_before), ("after", s.manual_after))
            ]
            vision = self.image_processor(images=images, return_tensors="pt")
            batch["pixel_values"], batch["image_grid_thw"] = vision["pixel_values"], vision["image_grid_thw"]
            merge = self.image_processor.merge_size**2
            counts = (vision["image_grid_thw"].prod(-1) // merge).tolist()
            image_tokens = [counts[2 * i : 2 * i + 2] for i in range(len(samples))]
        rows, label_rows = [], []
        for sample, n_images in zip(samples, image_tokens):
            prompt = self.prompt_ids(sample.instruction, n_images)
            answer = self.answer_ids(sample.pose_bins) if train else []
            rows.append(prompt + answer)
            label_rows.append([IGNORE_INDEX] * len(prompt) + answer[:POSE_LENGTH] + [IGNORE_INDEX] * (len(answer) > 0))
        width = max(len(r) for r in rows)
        input_ids = torch.full((len(rows), width), self.pad_id, dtype=torch.long)
        attention = torch.zeros((len(rows), width), dtype=torch.long)
        labels = torch.full((len(rows), width), IGNORE_INDEX, dtype=torch.long)
        for i, (row, label_row) in enumerate(zip(rows, label_rows)):
            input_ids[i, width - len(row) :] = torch.tensor(row)
            attention[i, width - len(row) :] = 1
            labels[i, width - len(row) :] = torch.tensor(label_row)
        batch |= {
            "input_ids": input_ids,
            "attention_mask": attention,
            "mm_token_type_ids": (input_ids == self.image_pad_id).long() * attention,
            "fixed_cloud": self._clouds([s.fixed_cloud for s in samples], "fixed"),
            "moving_cloud": self._clouds([s.moving_cloud for s in samples], "moving"),
        }
        if train:
            batch["labels"] = labels
        return batch

    def _clouds(self, clouds: list[Any], which: str) -> torch.Tensor:
        tensors = [as_cloud(c, f"sample {i}: {which} cloud", self.min_points) for i, c in enumerate(clouds)]
        sizes = {len(t) for t in tensors}
        if len(sizes) > 1:
            raise ValueError(f"{which} clouds of one batch must have the same number of points, got {sorted(sizes)}")
        return torch.stack(tensors)
