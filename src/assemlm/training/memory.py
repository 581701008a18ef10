"""How much GPU memory SFT of AssemLM takes per GPU, by strategy and GPU count (an estimate).

Model states are counted exactly from the parameters of the model at the profile's sizes
(built on the meta device, :func:`assemlm.model.factory.paper_size_model`): full fine-tuning
with AdamW under bf16 autocast keeps fp32 weights (4 B per parameter), fp32 gradients (4 B)
and two fp32 moments (8 B), 16 B per parameter, which

- ``ddp`` (profiles/accelerate/ddp.yaml) holds whole on every GPU;
- ``fsdp`` (profiles/accelerate/fsdp.yaml, ``fsdp_reshard_after_forward: true``) shards over
  the N GPUs (16 B / N), plus the largest wrapped unit gathered at a time;
- ``zero2`` (the same file with ``fsdp_reshard_after_forward: false``, DeepSpeed ZeRO-2's
  trade) shards gradients and moments (12 B / N) but keeps the weights gathered (4 B).

Activations are an estimate for a sequence of ``tokens`` per sample (two manuals, two
clouds, the instruction and the 9-token answer) under gradient checkpointing: each decoder
layer's bf16 input kept (2 B x tokens x hidden), one layer recomputed at a time
(34 B x tokens x hidden, Korthikanti et al. 2022 without the attention-score term, which
SDPA does not store), the vision tower likewise for its patches, and the fp32 logits with
their gradient (8 B x tokens x vocabulary). Run ``python -m assemlm.training.memory``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

GIB = 1024**3
STATE_BYTES = {"weights": 4, "grads": 4, "adam": 8}
STRATEGIES = ("ddp", "fsdp", "zero2")
#: An allowance for one instruction with its chat template (assumed, not measured).
INSTRUCTION_TOKENS = 96
ANSWER_TOKENS = 9


@dataclass(frozen=True)
class ModelSizes:
    """What the estimate needs of a model: parameters, the largest FSDP unit, and the shapes
    behind the activations."""

    parameters: int
    largest_unit: int  # parameters of the largest decoder layer or vision block
    text_layers: int
    text_hidden: int
    vocab: int
    vision_layers: int
    vision_hidden: int
    patches_per_image: int  # before the 2x2 merge
    tokens_per_image: int  # after it
    tokens_per_cloud: int


def model_sizes(params: Any) -> ModelSizes:
    """The sizes of AssemLM at ``params``' settings on Qwen3-VL-2B's architecture."""
    from assemlm.model import backbone as bb
    from assemlm.model.factory import paper_size_model

    model = paper_size_model(params)
    text, vision = model.config.vlm_config.text_config, model.config.vlm_config.vision_config
    units = [m for m in model.modules() if type(m).__name__ in ("Qwen3VLTextDecoderLayer", "Qwen3VLVisionBlock")]
    patches = (params.bench.manual_size // vision.patch_size) ** 2
    return ModelSizes(
        parameters=sum(p.numel() for p in model.parameters()),
        largest_unit=max(sum(p.numel() for p in u.parameters()) for u in units),
        text_layers=text.num_hidden_layers,
        text_hidden=text.hidden_size,
        vocab=text.vocab_size,
        vision_layers=vision.depth,
        vision_hidden=vision.hidden_size,
        patches_per_image=patches,
        tokens_per_image=bb.visual_tokens(params.bench.manual_size, model.config.vlm_config),
        tokens_per_cloud=params.model.tokens_per_cloud,
    )


def sequence_tokens(sizes: ModelSizes) -> int:
    """Tokens of one training sample: two manuals, two clouds, instruction, answer."""
    return 2 * sizes.tokens_per_image + 2 * sizes.tokens_per_cloud + INSTRUCTION_TOKENS + ANSWER_TOKENS


def state_bytes(sizes: ModelSizes, strategy: str, gpus: int) -> float:
    """Bytes of weights, gradients and AdamW moments per GPU."""
    p, per = sizes.parameters, sum(STATE_BYTES.values())
    if strategy == "ddp":
        return float(per * p)
    if strategy == "fsdp":
        return per * p / gpus + STATE_BYTES["weights"] * sizes.largest_unit
    if strategy == "zero2":
        return STATE_BYTES["weights"] * p + (per - STATE_BYTES["weights"]) * p / gpus
    raise ValueError(f"strategy {strategy!r}: expected one of {', '.join(STRATEGIES)}")


def activation_bytes(sizes: ModelSizes, batch: int) -> float:
    """Activation bytes of ``batch`` samples per GPU under gradient checkpointing."""
    s, h = sequence_tokens(sizes), sizes.text_hidden
    text = batch * (sizes.text_layers * 2 * s * h + 34 * s * h)
    v, hv = 2 * sizes.patches_per_image, sizes.vision_hidden
    vision = batch * (sizes.vision_layers * 2 * v * hv + 34 * v * hv)
    logits = batch * 8 * s * sizes.vocab
    return float(text + vision + logits)


def estimate_table(sizes: ModelSizes, batch: int, gpu_counts: tuple[int, ...] = (1, 2, 4, 8)) -> list[dict]:
    """Rows of (strategy, gpus, model states GiB, activations GiB, total GiB) per GPU."""
    act = activation_bytes(sizes, batch) / GIB
    rows = []
    for strategy in STRATEGIES:
        for gpus in gpu_counts:
            states = state_bytes(sizes, strategy, gpus) / GIB
            rows.append(
                {
                    "strategy": strategy,
                    "gpus": gpus,
                    "states_gib": states,
                    "activations_gib": act,
                    "total_gib": states + act,
                }
            )
    return rows


def markdown(rows: list[dict], sizes: ModelSizes, batch: int, gpu_gib: float) -> str:
    lines = [
        f"AssemLM SFT, {sizes.parameters / 1e9:.3f} B parameters, {sequence_tokens(sizes)} tokens per sample, "
        f"batch {batch} per GPU (estimate; fits = under {gpu_gib:.0f} GiB)",
        "",
        "| strategy | GPUs | model states (GiB) | activations (GiB) | total (GiB) | fits |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        fits = "yes" if r["total_gib"] <= gpu_gib else "no"
        lines.append(
            f"| {r['strategy']} | {r['gpus']} | {r['states_gib']:.1f} | {r['activations_gib']:.1f} | {r['total_gib']:.1f} | {fits} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from assemlm.config import PROJECT_ROOT, load_params, profile_overrides

    parser = argparse.ArgumentParser(prog="python -m assemlm.training.memory", description=__doc__.split("\n\n")[0])
    parser.add_argument("--profile", default="paper", help="profile whose model and batch sizes to use")
    parser.add_argument("--params", type=Path, default=PROJECT_ROOT / "params.yaml")
    parser.add_argument("--batch", type=int, help="samples per GPU (default: the profile's sft.batch_size)")
    parser.add_argument("--gpu-gib", type=float, default=80.0, help="memory of one GPU (H100: 80)")
    args = parser.parse_args(argv)
    params = load_params(args.params, overrides=profile_overrides(args.profile))
    batch = args.batch or params.sft.batch_size
    sizes = model_sizes(params)
    print(markdown(estimate_table(sizes, batch), sizes, batch, args.gpu_gib))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
