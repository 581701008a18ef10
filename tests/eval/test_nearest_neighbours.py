"""The nearest-neighbours baseline on a generated bench: a training step finds itself."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.bench.shards import read_pose_arrays
from assemlm.config import PROJECT_ROOT, load_params
from assemlm.eval import methods
from assemlm.eval.methods import METHODS
from assemlm.geometry.rotations import random_rotations
from assemlm.steps import StepBatch, StepSource


def _train_batch(bench, rotate: bool) -> StepBatch:
    a = read_pose_arrays(bench, "train", ("sample_id",))
    X_f, X_m, R, t = (a[k].astype(np.float64) for k in ("fixed_cloud", "moving_cloud", "label_R", "label_t"))
    if rotate:  # the same steps, both clouds rotated, the labels carried exactly
        rng = np.random.default_rng(0)
        Q_f, Q_m = random_rotations(rng, len(t)), random_rotations(rng, len(t))
        X_f, X_m = np.einsum("bnj,bij->bni", X_f, Q_f), np.einsum("bnj,bij->bni", X_m, Q_m)
        R = Q_f @ R @ Q_m.transpose(0, 2, 1)
        t = np.einsum("bij,bj->bi", Q_f, t)
    return StepBatch(X_f, X_m, R, t, StepSource(bench, "train", a["sample_id"]))


@pytest.mark.parametrize("rotate", [False, True])
def test_a_training_step_is_its_own_nearest_neighbour(bench, monkeypatch, tmp_path, rotate):
    """With one neighbour, a training step queried against the training split gets its own
    offset back: the moving part's centroid lands where the label puts it, in any input frame."""
    monkeypatch.setattr(methods, "NEIGHBOURS", 1)
    params = load_params(PROJECT_ROOT / "params.yaml")
    batch = _train_batch(bench, rotate)
    R_hat, t_hat = METHODS["nearest-neighbours"].predict(batch, params, tmp_path)
    np.testing.assert_array_equal(R_hat, np.broadcast_to(np.eye(3), R_hat.shape))
    c_m = batch.moving_cloud.mean(axis=1)
    placed = np.einsum("bij,bj->bi", batch.label_R, c_m) + batch.label_t
    np.testing.assert_allclose(t_hat + c_m, placed, atol=1e-4)


def test_needs_the_bench(tmp_path):
    params = load_params(PROJECT_ROOT / "params.yaml")
    batch = StepBatch(np.zeros((1, 8, 3)), np.zeros((1, 8, 3)), np.eye(3)[None], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="StepSource"):
        METHODS["nearest-neighbours"].predict(batch, params, tmp_path)
