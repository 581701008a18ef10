"""Overfit ladders: can each training stage memorise a few steps? A model that cannot has a
bug; the rung where memorising stops working tells where learning fails.

- :func:`overfit_warmup`: the warm-up model and its stage loss (:func:`.warmup.training_loss`,
  the stage's :class:`~.warmup.PoseDataset` augmentation) on a set of steps, then the
  metrics on those same steps with both input clouds in fresh uniform orientations (so an
  equivariant model must have learnt the pose, not the orientations it saw).
- :func:`overfit_sft`: AssemLM's token loss on a few prompts, then greedy decoding: the share
  of 9-token answers reproduced exactly.

``tests/training/test_overfit.py`` runs the fast rungs; ``benchmarks/bench_ladder.py`` the
longer ones on generated data.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from assemlm.config import WarmupConfig
from assemlm.geometry import metrics as gm
from assemlm.geometry.perturb import rotate_inputs
from assemlm.geometry.rotations import random_rotations
from assemlm.geometry.symmetry import rotate_classes
from assemlm.model.decoding import predict_samples
from assemlm.model.processor import PoseSample
from assemlm.model.warmup import WarmupPoseConfig, WarmupPoseModel
from assemlm.steps import StepBatch, mean_metrics, sample_metrics
from assemlm.training.loop import EpochShuffle, adamw, keep_freed_memory, lr_factor
from assemlm.training.warmup import PoseDataset, PosePairs, moving_classes, training_loss


@dataclass(frozen=True)
class RungResult:
    """One rung: ``metrics`` (means over the memorised steps), optimizer ``steps``, ``seconds``
    of training, and the last training loss."""

    metrics: dict[str, float]
    steps: int
    seconds: float
    final_loss: float


def warmup_metrics(
    model: WarmupPoseModel, pairs: PosePairs, classes: np.ndarray, seed: int, threshold: float = gm.SUCCESS_THRESHOLD
) -> dict[str, float]:
    """Mean metrics (with the symmetric rotation error, and the medians of both rotation
    errors) of ``model`` on ``pairs`` with each step's clouds in their own uniform
    orientations drawn from ``seed`` (labels and rotation ``classes`` carried exactly)."""
    batch = pairs.step_batch()
    rotations = random_rotations(np.random.default_rng(seed), 2 * len(batch.label_t)).reshape(-1, 2, 3, 3)
    X_f, X_m, R, t = rotate_inputs(
        batch.fixed_cloud, batch.moving_cloud, batch.label_R, batch.label_t, rotations[:, 0], rotations[:, 1]
    )
    R_hat, t_hat = model.predict(X_f, X_m)
    rotated = rotate_classes(classes.astype(np.float64), rotations[:, 1])
    values = sample_metrics(StepBatch(X_f, X_m, R, t), R_hat, t_hat, threshold, rotated)
    medians = {f"{k}_median": float(np.median(values[k])) for k in ("geodesic_deg", "symmetric_deg")}
    return mean_metrics(values) | medians


def overfit_warmup(
    pairs: PosePairs,
    config: WarmupPoseConfig,
    cfg: WarmupConfig,
    steps: int,
    seed: int = 0,
    eval_seed: int = 1,
    log_every: int = 0,
) -> tuple[WarmupPoseModel, RungResult]:
    """Train a fresh warm-up model of ``config`` for ``steps`` optimizer steps on ``pairs``
    with the stage's loss, augmentation, optimizer and schedule (``cfg``: lr, batch size,
    losses, ``augment``); the metrics are :func:`warmup_metrics` on ``pairs`` in orientations
    of ``eval_seed``. ``log_every > 0`` prints the loss. One process, the current threads."""
    torch.manual_seed(seed)
    model = WarmupPoseModel(config)
    classes = moving_classes(pairs, progress=False)
    dataset = PoseDataset(pairs, cfg.augment, seed, classes if cfg.rotation_loss == "symmetric" else None)
    sampler = EpochShuffle(len(dataset), seed)
    # Fewer steps than a batch: one batch of all of them (augmented anew every epoch).
    loader = DataLoader(dataset, batch_size=min(cfg.batch_size, len(dataset)), sampler=sampler, drop_last=True)
    keep_freed_memory()
    optimizer = adamw(model.parameters(), cfg.lr, cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, steps, cfg.warmup_steps))
    model.train()
    started, step, epoch, loss = time.perf_counter(), 0, 0, None
    while step < steps:
        sampler.set_epoch(epoch)
        dataset.set_epoch(epoch)
        for batch in loader:
            loss = training_loss(model, batch, cfg)
            optimizer.zero_grad(set_to_none=True)
            loss.total.backward()
            loss = type(loss)(*(v.detach() for v in (loss.total, loss.translation, loss.rotation, loss.contact)))
            if cfg.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            optimizer.step()
            scheduler.step()
            step += 1
            if log_every and step % log_every == 0:
                print(
                    f"  step {step}: loss {float(loss.total):.4f} (translation {float(loss.translation):.4f}, "
                    f"rotation {np.degrees(float(loss.rotation)):.1f} deg)",
                    flush=True,
                )
            if step >= steps:
                break
        epoch += 1
    seconds = time.perf_counter() - started
    metrics = warmup_metrics(model, pairs, classes, eval_seed)
    return model, RungResult(metrics, steps, seconds, float(loss.total))


def exact_answers(model: Any, processor: Any, samples: list[PoseSample], mode: str = "constrained") -> np.ndarray:
    """``(B,)`` bool: whether greedy decoding reproduces each sample's 9 pose bins exactly."""
    was_training = model.training
    model.eval()
    predicted = predict_samples(
        model,
        processor,
        [PoseSample(s.fixed_cloud, s.moving_cloud, s.manual_before, s.manual_after, s.instruction) for s in samples],
        mode,
    )
    model.train(was_training)
    labels = np.stack([np.asarray(s.pose_bins) for s in samples])
    return (predicted.bins == labels).all(axis=1)


def overfit_sft(
    model: Any,
    processor: Any,
    samples: list[PoseSample],
    steps: int,
    lr: float = 1e-3,
    batch_size: int = 4,
    seed: int = 0,
    log_every: int = 0,
) -> RungResult:
    """Train ``model`` (AssemLM, in place) for ``steps`` AdamW steps of its token loss on
    ``samples`` (shuffled batches of ``batch_size``, constant ``lr``); ``metrics``: the share of
    exactly reproduced answers (``exact``)."""
    keep_freed_memory()
    optimizer = adamw(model.parameters(), lr)
    rng = np.random.default_rng(seed)
    model.train()
    started, order, loss = time.perf_counter(), [], None
    for step in range(1, steps + 1):
        if len(order) < batch_size:
            order += rng.permutation(len(samples)).tolist()
        picked, order = order[:batch_size], order[batch_size:]
        loss = model(**processor([samples[i] for i in picked], train=True)).loss
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        loss = loss.detach()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        if log_every and step % log_every == 0:
            print(f"  step {step}: token loss {float(loss):.4f}", flush=True)
    seconds = time.perf_counter() - started
    exact = exact_answers(model, processor, samples)
    return RungResult({"exact": float(exact.mean())}, steps, seconds, float(loss))
