"""Warm-up losses: zero at the label, positive elsewhere, the geodesic closed form, gradients;
the contact targets and loss by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from assemlm.geometry.losses import (
    assembled_moving,
    contact_loss,
    contact_targets,
    pose_loss,
    rotation_geodesic,
    translation_euclidean,
    translation_l1,
)
from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9
from assemlm.geometry.rotations import axis_angle_to_matrix, random_rotations


def _labels(n: int, seed: int = 0) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    R = torch.from_numpy(random_rotations(rng, n))
    t = torch.from_numpy(rng.uniform(-0.5, 0.5, (n, 3)))
    return pose9_from_rt(R, t)


def test_zero_at_the_label_with_finite_gradients():
    true9 = _labels(5)
    pred9 = true9.clone().requires_grad_(True)
    loss = pose_loss(pred9, true9)
    assert loss.total.item() == pytest.approx(0.0, abs=1e-7)
    loss.total.backward()
    assert torch.isfinite(pred9.grad).all()


def test_positive_away_from_the_label():
    true9 = _labels(6)
    other = _labels(6, seed=1)
    per_sample = pose_loss(other, true9, reduction="none")
    assert (per_sample.translation > 0).all() and (per_sample.rotation > 0).all()
    assert per_sample.total.shape == (6,)


@settings(max_examples=40, deadline=None)
@given(angle=st.floats(0.01, math.pi - 0.01), seed=st.integers(0, 10_000))
def test_geodesic_equals_the_rotation_angle(angle: float, seed: int):
    """Rotating the label by ``angle`` about any axis costs exactly ``angle`` radians."""
    rng = np.random.default_rng(seed)
    R = random_rotations(rng)
    axis = rng.standard_normal(3)
    R_pred = R @ axis_angle_to_matrix(axis / np.linalg.norm(axis), angle)
    value = rotation_geodesic(torch.from_numpy(R_pred)[None], torch.from_numpy(R)[None])
    assert value.item() == pytest.approx(angle, abs=1e-9)


def test_translation_l1_by_hand_and_weights():
    t_true = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    t_pred = torch.tensor([[0.3, -0.3, 0.0], [1.0, 2.0, 4.5]])
    assert translation_l1(t_pred, t_true, "none").tolist() == pytest.approx([0.2, 0.5])
    R = torch.eye(3).expand(2, 3, 3)
    loss = pose_loss(pose9_from_rt(R, t_pred), pose9_from_rt(R, t_true), translation_weight=2.0, rotation_weight=5.0)
    assert loss.translation.item() == pytest.approx(0.35)
    assert loss.rotation.item() == pytest.approx(0.0, abs=1e-7)
    assert loss.total.item() == pytest.approx(0.7)


def test_translation_euclidean_by_hand_frame_independent_and_finite_at_zero():
    t_true = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    t_pred = torch.tensor([[0.3, -0.4, 0.0], [1.0, 2.0, 3.0]], requires_grad=True)
    assert translation_euclidean(t_pred, t_true, "none").tolist() == pytest.approx([0.5, 0.0])
    translation_euclidean(t_pred, t_true).backward()
    assert torch.isfinite(t_pred.grad).all()
    assert t_pred.grad[0].tolist() == pytest.approx([0.3, -0.4, 0.0])  # the unit vector (0.6, -0.8, 0) / 2 samples
    assert t_pred.grad[1].tolist() == [0.0, 0.0, 0.0]
    R = torch.from_numpy(random_rotations(np.random.default_rng(0), 1)[0]).float()
    rotated = translation_euclidean(t_pred.detach() @ R.T, t_true @ R.T, "none")
    assert rotated.tolist() == pytest.approx([0.5, 0.0], abs=1e-6)
    Rs = torch.eye(3).expand(2, 3, 3)
    loss = pose_loss(pose9_from_rt(Rs, t_pred.detach()), pose9_from_rt(Rs, t_true), translation="euclidean")
    assert loss.translation.item() == pytest.approx(0.25)
    with pytest.raises(ValueError, match="translation loss must be one of"):
        pose_loss(pose9_from_rt(Rs, t_true), pose9_from_rt(Rs, t_true), translation="l2")


def test_unnormalized_prediction_columns_are_gram_schmidt():
    """The head's raw 9-vector need not hold orthonormal columns: scaling and skewing the
    columns within their plane leaves the rotation, so the rotation loss, unchanged."""
    true9 = _labels(4)
    c1, c2 = true9[:, 3:6], true9[:, 6:9]
    skewed = torch.cat([true9[:, :3], 3.0 * c1, 0.5 * c2 + 0.7 * c1], dim=1)
    assert pose_loss(skewed, true9).rotation.item() == pytest.approx(0.0, abs=1e-6)


def test_bad_shapes_and_reduction():
    with pytest.raises(ValueError, match="end in 9"):
        pose_loss(torch.zeros(2, 6), torch.zeros(2, 6))
    with pytest.raises(ValueError, match="reduction"):
        translation_l1(torch.zeros(2, 3), torch.zeros(2, 3), "sum")


def test_contact_targets_by_hand():
    """Points at distance 0, 0.05 and 0.1 from the nearest other point, radius 0.05:
    exp(0), exp(-1), exp(-2)."""
    points = torch.tensor([[[0.0, 0, 0], [0.0, 0.05, 0], [0.3, 0, 0]]], dtype=torch.float64)
    other = torch.tensor([[[0.0, 0, 0], [0.4, 0, 0], [5.0, 5, 5]]], dtype=torch.float64)
    expected = torch.tensor([[1.0, math.exp(-1), math.exp(-2)]], dtype=torch.float64)
    torch.testing.assert_close(contact_targets(points, other, 0.05), expected, atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="radius must be positive"):
        contact_targets(points, other, 0.0)


def test_contact_loss_by_hand_and_smallest_at_the_targets_logits():
    targets = torch.tensor([[1.0, math.exp(-1)], [0.5, 0.0]], dtype=torch.float64)
    logits = torch.tensor([[0.0, 2.0], [-1.0, 3.0]], dtype=torch.float64)

    def bce(x: float, y: float) -> float:
        p = 1 / (1 + math.exp(-x))
        return -(y * math.log(p) + (1 - y) * math.log(1 - p))

    per_sample = [(bce(0.0, 1.0) + bce(2.0, math.exp(-1))) / 2, (bce(-1.0, 0.5) + bce(3.0, 0.0)) / 2]
    torch.testing.assert_close(contact_loss(logits, targets, "none"), torch.tensor(per_sample, dtype=torch.float64))
    assert contact_loss(logits, targets).item() == pytest.approx(sum(per_sample) / 2, rel=1e-12)
    inner = torch.tensor([[0.3, 0.7]], dtype=torch.float64)
    at_target = contact_loss(torch.logit(inner), inner).item()
    assert contact_loss(torch.logit(inner) + 0.1, inner).item() > at_target
    assert contact_loss(torch.logit(inner) - 0.1, inner).item() > at_target
    with pytest.raises(ValueError, match="same shape"):
        contact_loss(logits, targets[:, :1])


def test_assembled_moving_is_the_labels_placement():
    true9 = _labels(3)
    R, t = (torch.as_tensor(x) for x in (rt_from_pose9(true9)))
    moving = torch.randn(3, 7, 3, dtype=torch.float64)
    expected = torch.einsum("bij,bnj->bni", R, moving) + t[:, None]
    torch.testing.assert_close(assembled_moving(moving, true9), expected, atol=1e-12, rtol=0)
