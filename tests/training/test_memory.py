"""The per-GPU memory estimate of SFT (assemlm.training.memory): hand-computed values."""

from __future__ import annotations

import pytest

from assemlm.training.memory import (
    ModelSizes,
    activation_bytes,
    estimate_table,
    main,
    sequence_tokens,
    state_bytes,
)

SIZES = ModelSizes(
    parameters=1000,
    largest_unit=10,
    text_layers=2,
    text_hidden=4,
    vocab=50,
    vision_layers=1,
    vision_hidden=2,
    patches_per_image=16,
    tokens_per_image=4,
    tokens_per_cloud=3,
)


def test_model_states_per_strategy():
    assert state_bytes(SIZES, "ddp", 8) == 16_000
    assert state_bytes(SIZES, "fsdp", 4) == 16_000 / 4 + 4 * 10
    assert state_bytes(SIZES, "zero2", 4) == 4 * 1000 + 12 * 1000 / 4
    with pytest.raises(ValueError, match="strategy 'zero3'"):
        state_bytes(SIZES, "zero3", 2)


def test_activations_by_hand():
    s = 2 * 4 + 2 * 3 + 96 + 9  # 119 tokens
    assert sequence_tokens(SIZES) == s
    text = 2 * 2 * s * 4 + 34 * s * 4
    vision = 1 * 2 * 32 * 2 + 34 * 32 * 2
    assert activation_bytes(SIZES, 3) == 3 * (text + vision + 8 * s * 50)


def test_sharding_shrinks_the_states_and_the_table_covers_every_strategy():
    rows = estimate_table(SIZES, batch=1, gpu_counts=(1, 8))
    assert [(r["strategy"], r["gpus"]) for r in rows] == [(s, n) for s in ("ddp", "fsdp", "zero2") for n in (1, 8)]
    by = {(r["strategy"], r["gpus"]): r["states_gib"] for r in rows}
    assert by["fsdp", 8] < by["zero2", 8] < by["ddp", 8] == by["ddp", 1]


def test_the_paper_profile_table(capsys):
    assert main(["--profile", "paper"]) == 0
    out = capsys.readouterr().out
    assert "| ddp | 8 | 31.9 |" in out  # 16 B x 2.14 B parameters
    assert "batch 4 per GPU" in out and "2.13" in out
