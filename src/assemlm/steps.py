"""A batch of AssemBench steps as the evaluated methods and the trainers' validation see them,
and the metrics of predictions on it: shared by :mod:`assemlm.eval` and :mod:`assemlm.training`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assemlm.geometry.metrics import pose_metrics


@dataclass(frozen=True)
class StepSource:
    """Where a batch's steps are stored: methods that also read manuals and instructions
    (AssemLM) look their rows up by ``sample_ids`` in ``split`` of ``bench_dir``."""

    bench_dir: Path
    split: str
    sample_ids: np.ndarray  # (B,) str


@dataclass(frozen=True)
class StepBatch:
    """B steps as the model sees them, with their labels (canonical units, fixed input frame)."""

    fixed_cloud: np.ndarray  # (B, N, 3)
    moving_cloud: np.ndarray  # (B, N, 3)
    label_R: np.ndarray  # (B, 3, 3)
    label_t: np.ndarray  # (B, 3)
    source: StepSource | None = None


def sample_metrics(
    batch: StepBatch, R_hat: np.ndarray, t_hat: np.ndarray, threshold: float, classes: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Per-sample values ``(B,)`` of every table metric (:func:`~assemlm.geometry.metrics.pose_metrics`)
    of the poses ``R_hat (B, 3, 3)``, ``t_hat (B, 3)``; with the steps' rotation ``classes``
    also the symmetric rotation error."""
    return pose_metrics(
        batch.fixed_cloud, batch.moving_cloud, batch.label_R, batch.label_t, R_hat, t_hat, threshold, classes
    )


def mean_metrics(values: dict[str, np.ndarray]) -> dict[str, float]:
    """The mean of each of :func:`sample_metrics`' values (SR as a share)."""
    return {k: float(np.mean(v)) for k, v in values.items()}
