"""The slot-ambiguity oracle on a generated bench (four-leg tables: four identical legs)."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.bench.shards import read_split
from assemlm.config import PROJECT_ROOT, load_params
from assemlm.eval.evaluate import load_batch, rotated_batch
from assemlm.eval.methods import METHODS
from assemlm.steps import StepBatch


def _placed_centroids(batch: StepBatch, t: np.ndarray) -> np.ndarray:
    """``(B, 3)`` centroid of the moving part placed by the label's rotation and ``t``."""
    return np.einsum("bij,bj->bi", batch.label_R, batch.moving_cloud.mean(axis=1)) + t


def test_identical_remaining_parts_are_averaged_and_a_unique_part_is_placed_exactly(bench, tmp_path):
    """A table's first leg after the top has three identical legs left: the prediction is
    their mean assembled centroid, read off the labels of the steps that place them; the
    last leg, and every part with no twin left, is placed exactly."""
    params = load_params(PROJECT_ROOT / "params.yaml")
    batch, ids = load_batch(bench, "train")
    rows = read_split(bench, "train", columns=["sample_id", "object_id", "moving_part_name", "A_f", "b_f"]).to_pylist()
    R_hat, t_hat = METHODS["slot-ambiguity"].predict(batch, params, tmp_path)
    np.testing.assert_array_equal(R_hat, batch.label_R)
    # Canonical assembled centroids: from the fixed input frame back through (A_f, b_f).
    A_f = np.array([r["A_f"] for r in rows]).reshape(-1, 3, 3)
    b_f = np.array([r["b_f"] for r in rows])
    to_canonical = lambda i, x: A_f[i].T @ (x - b_f[i])  # noqa: E731
    label_centroid = {
        (r["object_id"], r["moving_part_name"]): to_canonical(i, c)
        for i, (r, c) in enumerate(zip(rows, _placed_centroids(batch, batch.label_t)))
    }
    predicted = _placed_centroids(batch, t_hat)
    legs = ("leg_front_right", "leg_back_left", "leg_back_right")
    checked = {"first": 0, "last": 0, "unique": 0}
    for i, r in enumerate(rows):
        name = r["moving_part_name"]
        if name == "leg_front_right":
            expected = np.mean([label_centroid[(r["object_id"], leg)] for leg in legs], axis=0)
            np.testing.assert_allclose(to_canonical(i, predicted[i]), expected, atol=1e-5)
            assert np.linalg.norm(t_hat[i] - batch.label_t[i]) > 0.01
            checked["first"] += 1
        elif name in ("leg_back_right", "tabletop") or not r["object_id"].startswith("four_leg_table"):
            np.testing.assert_allclose(t_hat[i], batch.label_t[i], atol=1e-5)
            checked["last" if name == "leg_back_right" else "unique"] += 1
    assert checked["first"] > 0 and checked["last"] > 0 and checked["unique"] > 0, checked


def test_the_prediction_follows_the_input_frame(bench, tmp_path):
    """On independently rotated inputs (test_so3) each step's error is the same."""
    params = load_params(PROJECT_ROOT / "params.yaml")
    batch, ids = load_batch(bench, "train")
    errors = []
    for b in (batch, rotated_batch(batch, ids["sample_id"], seed=3)):
        _, t_hat = METHODS["slot-ambiguity"].predict(b, params, tmp_path)
        errors.append(np.linalg.norm(t_hat - b.label_t, axis=1))
    np.testing.assert_allclose(errors[1], errors[0], atol=1e-6)
    assert errors[0].max() > 0.01  # the table legs


def test_needs_the_split(tmp_path):
    params = load_params(PROJECT_ROOT / "params.yaml")
    batch = StepBatch(np.zeros((1, 8, 3)), np.zeros((1, 8, 3)), np.eye(3)[None], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="StepSource"):
        METHODS["slot-ambiguity"].predict(batch, params, tmp_path)
