"""The fast rungs of the overfit ladders (benchmarks/bench_ladder.py runs the longer ones):
the warm-up memorises one asymmetric pair seen in random orientations, and SFT memorises a
set of answers, also when only the manual tells the steps apart."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assemlm.config import PROJECT_ROOT, load_params
from assemlm.geometry.rotations import random_rotations
from assemlm.geometry.symmetry import self_symmetries
from assemlm.geometry.tokenizer import NUM_POSE_BINS, POSE_LENGTH
from assemlm.model.encoders import EncoderConfig
from assemlm.model.factory import build_assemlm
from assemlm.model.processor import PoseSample
from assemlm.model.warmup import WarmupPoseConfig
from assemlm.training.overfit import overfit_sft, overfit_warmup
from assemlm.training.warmup import PosePairs

POINTS = 64
#: The SFT rungs' tiny AssemLM (the tiny backbone, a narrow encoder, 64 px manuals).
TINY_SFT = {"model.encoder_width": 16, "model.knn": 4, "model.tokens_per_cloud": 4, "bench.manual_size": 64}


def tripod(lengths: tuple[float, float, float], rng: np.random.Generator, n: int = POINTS) -> np.ndarray:
    """Points along three perpendicular segments of distinct lengths from one corner, jittered:
    no rotation but the identity maps it onto itself."""
    per = [n - 2 * (n // 3), n // 3, n // 3]
    segments = [np.outer(np.linspace(0, length, k), np.eye(3)[i]) for i, (length, k) in enumerate(zip(lengths, per))]
    return np.concatenate(segments) + rng.normal(scale=0.005, size=(n, 3))


def one_pair(copies: int = 8) -> PosePairs:
    rng = np.random.default_rng(0)
    fixed, moving = tripod((0.6, 0.4, 0.25), rng), tripod((0.3, 0.2, 0.1), rng)
    assert len(self_symmetries(fixed)) == len(self_symmetries(moving)) == 1
    R, t = random_rotations(rng), np.array([0.1, -0.2, 0.25])
    repeat = lambda a: np.repeat(a[None], copies, axis=0)  # noqa: E731
    return PosePairs(
        np.array(["pair"] * copies),
        repeat(fixed).astype(np.float32),
        repeat(moving).astype(np.float32),
        repeat(R),
        repeat(t),
    )


def test_the_warmup_memorises_one_asymmetric_pair_under_so3():
    """Both clouds in a new uniform orientation every time (training and test): under 2 degrees
    and 0.005 RMSE(T) on fresh orientations, the symmetric error equal to the geodesic one."""
    torch.set_num_threads(1)
    cfg = load_params(PROJECT_ROOT / "params.yaml").warmup.model_copy(
        update={"lr": 5e-3, "batch_size": 8, "grad_clip": 1.0, "warmup_steps": 0, "augment": "so3"}
    )
    config = WarmupPoseConfig(encoder=EncoderConfig(width=16, channels=8, knn=8), head="kabsch", vectors=8, hidden=64)
    _, result = overfit_warmup(one_pair(), config, cfg, steps=600)
    m = result.metrics
    assert m["geodesic_deg"] < 2.0 and m["rmse_t"] < 0.005, m
    assert m["symmetric_deg"] == pytest.approx(m["geodesic_deg"])
    assert m["sr"] == 1.0


def _image(rng: np.random.Generator) -> np.ndarray:
    return rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)


def _answer(rng: np.random.Generator) -> np.ndarray:
    return rng.integers(0, NUM_POSE_BINS, POSE_LENGTH)


@pytest.fixture
def tiny_assemlm():
    torch.set_num_threads(1)  # as `make test` runs every worker; the step counts are for one thread
    return build_assemlm(load_params(PROJECT_ROOT / "params.yaml", overrides=TINY_SFT))


def test_sft_memorises_the_answers_of_sixteen_steps(tiny_assemlm):
    model, processor = tiny_assemlm
    rng = np.random.default_rng(0)
    steps = [
        PoseSample(
            rng.normal(size=(48, 3)).astype(np.float32),
            rng.normal(size=(48, 3)).astype(np.float32),
            _image(rng),
            _image(rng),
            "Put the leg under the seat.",
            _answer(rng),
        )
        for _ in range(16)
    ]
    # 400 steps: 350 gave 100% on one thread, 300 gave 94%, 250 gave 56%
    result = overfit_sft(model, processor, steps, steps=400, lr=5e-3)
    assert result.metrics["exact"] >= 0.95, result


def test_sft_reads_the_manual_when_nothing_else_tells_the_steps_apart(tiny_assemlm):
    """Sixteen steps with the same clouds, instruction and before-image, each with its own
    after-image and answer: the prompts differ in their pixels only, so every exact answer
    beyond one is read from the manual."""
    model, processor = tiny_assemlm
    rng = np.random.default_rng(1)
    fixed, moving = rng.normal(size=(48, 3)).astype(np.float32), rng.normal(size=(48, 3)).astype(np.float32)
    before = _image(rng)
    steps = [
        PoseSample(fixed, moving, before, _image(rng), "Put the leg under the seat.", _answer(rng)) for _ in range(16)
    ]
    prompts = processor(
        [PoseSample(s.fixed_cloud, s.moving_cloud, s.manual_before, s.manual_after, s.instruction) for s in steps],
        train=False,
    )
    for key in ("input_ids", "attention_mask", "fixed_cloud", "moving_cloud"):
        assert all(torch.equal(prompts[key][0], row) for row in prompts[key]), key
    # 350 steps: 300 gave 100% on one thread (and 94% with other clouds, before the fused AdamW)
    result = overfit_sft(model, processor, steps, steps=350, lr=5e-3)
    assert result.metrics["exact"] >= 0.95, result
