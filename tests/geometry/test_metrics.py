"""Metrics (DESIGN 6): chamfer, SCD, SCD(R), SCD-shape, RMSE(T), geodesic error, SR."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from assemlm.geometry.metrics import (
    chamfer_sq,
    geodesic_error_deg,
    rmse_translation,
    scd,
    scd_rotation,
    scd_shape,
    success_rate,
)
from assemlm.geometry.rotations import axis_angle_to_matrix, random_rotations

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)
FAST = settings(max_examples=50, deadline=None)


# ----------------------------------------------------------------------------- chamfer_sq
def test_chamfer_hand_computed() -> None:
    A = np.array([[0.0, 0.0, 0.0]])
    B = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    # A -> B: min |a - b|^2 = 1, mean over A = 1; B -> A: (1 + 4) / 2 = 2.5; summed: 3.5.
    assert chamfer_sq(A, B) == 3.5
    assert chamfer_sq(B, A) == 3.5
    C = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    D = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    # C -> D: (0 + 1) / 2; D -> C: (0 + 9) / 2 (nearest to (0, 3, 0) is the origin): 0.5 + 4.5.
    assert chamfer_sq(C, D) == pytest.approx(5.0, abs=1e-15)
    assert chamfer_sq(C, C) == 0.0


@FAST
@given(seed=SEEDS, n=st.integers(1, 40), m=st.integers(1, 40))
def test_chamfer_symmetric_nonnegative_and_matches_brute_force(seed: int, n: int, m: int) -> None:
    rng = np.random.default_rng(seed)
    A, B = rng.standard_normal((n, 3)), rng.standard_normal((m, 3))
    d = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    expected = d.min(axis=1).mean() + d.min(axis=0).mean()
    assert chamfer_sq(A, B) == pytest.approx(expected, rel=1e-12)
    assert chamfer_sq(A, B) == pytest.approx(chamfer_sq(B, A), rel=1e-12)
    assert chamfer_sq(A, B) >= 0


def test_chamfer_batch_equals_loop_and_chunking_is_invisible() -> None:
    rng = np.random.default_rng(0)
    A, B = rng.standard_normal((2, 5, 30, 3)), rng.standard_normal((2, 5, 20, 3))
    batched = chamfer_sq(A, B)
    assert batched.shape == (2, 5)
    looped = np.array([[chamfer_sq(A[i, j], B[i, j]) for j in range(5)] for i in range(2)])
    np.testing.assert_allclose(batched, looped, rtol=1e-14)
    np.testing.assert_array_equal(chamfer_sq(A, B, max_pairs=1), batched)  # one sample per chunk
    np.testing.assert_array_equal(chamfer_sq(A, B, max_pairs=1800), batched)  # three per chunk
    # Broadcasting one cloud against a batch.
    one_vs_many = np.array([chamfer_sq(A[0, 0], B[0, j]) for j in range(5)])
    np.testing.assert_allclose(chamfer_sq(A[0, 0], B[0]), one_vs_many, rtol=1e-14)
    assert chamfer_sq(A[:0], B[:0]).shape == (0, 5)


def test_chamfer_numpy_and_torch_agree() -> None:
    rng = np.random.default_rng(1)
    A, B = rng.standard_normal((4, 50, 3)), rng.standard_normal((4, 60, 3))
    as_numpy = chamfer_sq(A, B)
    as_torch = chamfer_sq(torch.from_numpy(A), torch.from_numpy(B))
    assert isinstance(as_numpy, np.ndarray) and isinstance(as_torch, torch.Tensor)
    np.testing.assert_array_equal(as_torch.numpy(), as_numpy)
    as_float32 = chamfer_sq(torch.from_numpy(A).float(), torch.from_numpy(B).float())
    np.testing.assert_allclose(as_float32.numpy(), as_numpy, rtol=1e-5)


def test_chamfer_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="A must"):
        chamfer_sq(np.zeros((0, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="B must"):
        chamfer_sq(np.zeros((4, 3)), np.zeros((4, 2)))


# ----------------------------------------------------------------------------- SCD family
def sample(seed: int, batch: int | None = None) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    lead = () if batch is None else (batch,)
    X_f = rng.uniform(-0.5, 0.5, (*lead, 64, 3))
    X_m = rng.uniform(-0.3, 0.3, (*lead, 48, 3))
    R = random_rotations(rng) if batch is None else random_rotations(rng, batch)
    t = rng.uniform(-0.5, 0.5, (*lead, 3))
    return X_f, X_m, R, t


@FAST
@given(seed=SEEDS)
def test_all_scd_are_zero_at_the_label(seed: int) -> None:
    X_f, X_m, R, t = sample(seed)
    assert scd(X_m, R, t, R, t) == 0.0
    assert scd_rotation(X_m, R, t, R) == 0.0
    assert scd_shape(X_f, X_m, R, t, R, t) == 0.0


def test_scd_hand_computed_on_one_point() -> None:
    """One moving point: S and S_hat are single points, so SCD = 2 |S_hat - S|^2."""
    X_m = np.array([[1.0, 0.0, 0.0]])
    R, t = np.eye(3), np.zeros(3)
    delta = np.array([0.1, -0.2, 0.2])  # |delta|^2 = 0.09
    assert scd(X_m, R, t, R, t + delta) == pytest.approx(0.18, abs=1e-15)
    # A 90 degree turn about z moves (1, 0, 0) to (0, 1, 0): |d|^2 = 2, so SCD(R) = 4.
    Rz = axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    assert scd_rotation(X_m, R, t, Rz) == pytest.approx(4.0, abs=1e-15)
    # Whole shape with one far fixed point: each direction averages |delta|^2 over 2 points.
    X_f = np.array([[5.0, 5.0, 5.0]])
    assert scd_shape(X_f, X_m, R, t, R, t + delta) == pytest.approx(0.09, abs=1e-15)


@FAST
@given(seed=SEEDS)
def test_scd_rotation_ignores_translation(seed: int) -> None:
    X_f, X_m, R, t = sample(seed)
    rng = np.random.default_rng(seed + 1)
    R_hat, t_hat = random_rotations(rng), t + rng.uniform(-0.3, 0.3, 3)
    assert scd_rotation(X_m, R, t, R) == 0.0
    assert scd(X_m, R, t, R, t_hat) > 0.0  # SCD itself does see the translation error
    assert scd_rotation(X_m, R, t, R_hat) == pytest.approx(scd(X_m, R, t, R_hat, t), rel=1e-12)
    # The label translation moves both clouds: the value does not depend on it.
    assert scd_rotation(X_m, R, t, R_hat) == pytest.approx(scd_rotation(X_m, R, 0 * t, R_hat), rel=1e-9)


def test_scd_is_invariant_to_a_common_rigid_motion() -> None:
    X_f, X_m, R, t = sample(3)
    rng = np.random.default_rng(3)
    R_hat, t_hat = random_rotations(rng), rng.uniform(-0.5, 0.5, 3)
    G, g = random_rotations(rng), rng.uniform(-1, 1, 3)
    # Applying (G, g) after both poses: S -> S @ G.T + g for label and prediction alike.
    moved = scd(X_m, G @ R, G @ t + g, G @ R_hat, G @ t_hat + g)
    assert moved == pytest.approx(scd(X_m, R, t, R_hat, t_hat), rel=1e-10)


def test_scd_batch_equals_loop_and_torch_agrees() -> None:
    X_f, X_m, R, t = sample(4, batch=6)
    rng = np.random.default_rng(4)
    R_hat, t_hat = random_rotations(rng, 6), rng.uniform(-0.5, 0.5, (6, 3))
    for fn, args in (
        (scd, (X_m, R, t, R_hat, t_hat)),
        (scd_rotation, (X_m, R, t, R_hat)),
        (scd_shape, (X_f, X_m, R, t, R_hat, t_hat)),
    ):
        batched = fn(*args)
        assert batched.shape == (6,)
        looped = np.array([fn(*(a[i] for a in args)) for i in range(6)])
        np.testing.assert_allclose(batched, looped, rtol=1e-13)
        as_torch = fn(*(torch.from_numpy(a) for a in args))
        assert isinstance(as_torch, torch.Tensor)
        np.testing.assert_allclose(as_torch.numpy(), batched, rtol=1e-15)
    # One shared cloud against a batch of poses.
    assert scd(X_m[0], R, t, R_hat, t_hat).shape == (6,)


def test_scd_shape_is_the_secondary_whole_shape_value() -> None:
    """Fixed points count as matched in both directions, so a wrong pose scores lower on the
    whole shape than on the moving part (why DESIGN 6 keeps it secondary)."""
    X_f, X_m, R, t = sample(5)
    R_hat = random_rotations(np.random.default_rng(5))
    assert 0 < scd_shape(X_f, X_m, R, t, R_hat, t) < scd(X_m, R, t, R_hat, t)


def test_scd_is_differentiable_in_torch() -> None:
    X_f, X_m, R, t = (torch.from_numpy(a) for a in sample(6))
    t_hat = (t + 0.1).requires_grad_()
    value = scd(X_m, R, t, R, t_hat)
    value.backward()
    assert torch.isfinite(t_hat.grad).all() and t_hat.grad.abs().sum() > 0
    # At the label every distance is 0: the gradient is 0, not NaN.
    t_label = t.clone().requires_grad_()
    scd(X_m, R, t, R, t_label).backward()
    assert torch.equal(t_label.grad, torch.zeros_like(t))


# ----------------------------------------------------------------------------- RMSE(T)
def test_rmse_translation_pins_the_formula() -> None:
    """sqrt(mean over x, y, z of squared error), not the per-axis-then-average MAE variant."""
    t = np.zeros(3)
    t_hat = np.array([0.3, 0.0, 0.4])
    ours = rmse_translation(t, t_hat)
    assert ours == pytest.approx(math.sqrt((0.09 + 0.16) / 3), abs=1e-15)  # 0.288675...
    assert ours == pytest.approx(0.28867513459481287, abs=1e-15)
    # The wrong formula: sqrt over a size-1 axis leaves |error| per entry, then the mean: MAE.
    wrong = np.sqrt(((t_hat - t)[:, None] ** 2).mean(axis=1)).mean()
    assert wrong == pytest.approx(0.7 / 3, abs=1e-15)  # 0.2333...
    assert abs(ours - wrong) > 0.05


def test_rmse_translation_batched_and_torch() -> None:
    rng = np.random.default_rng(7)
    t, t_hat = rng.standard_normal((4, 5, 3)), rng.standard_normal((4, 5, 3))
    batched = rmse_translation(t, t_hat)
    assert batched.shape == (4, 5)
    np.testing.assert_allclose(batched[2, 3], np.sqrt(np.mean((t_hat[2, 3] - t[2, 3]) ** 2)), rtol=1e-15)
    np.testing.assert_array_equal(rmse_translation(torch.from_numpy(t), torch.from_numpy(t_hat)).numpy(), batched)
    with pytest.raises(ValueError):
        rmse_translation(np.zeros(2), np.zeros(2))


# ----------------------------------------------------------------------------- geodesic error
@FAST
@given(seed=SEEDS, degrees=st.floats(0.0, 180.0))
def test_geodesic_error_deg_closed_form(seed: int, degrees: float) -> None:
    rng = np.random.default_rng(seed)
    R = random_rotations(rng)
    Q = axis_angle_to_matrix(rng.standard_normal(3), np.deg2rad(degrees))
    assert geodesic_error_deg(R, R @ Q) == pytest.approx(degrees, abs=1e-9)
    assert geodesic_error_deg(R, Q @ R) == pytest.approx(degrees, abs=1e-9)


def test_geodesic_error_deg_batched() -> None:
    axes = np.eye(3)
    Q = axis_angle_to_matrix(axes, np.deg2rad(np.array([10.0, 90.0, 180.0])))
    np.testing.assert_allclose(geodesic_error_deg(np.eye(3), Q), [10.0, 90.0, 180.0], atol=1e-12)
    as_torch = geodesic_error_deg(torch.eye(3, dtype=torch.float64), torch.from_numpy(Q))
    np.testing.assert_allclose(as_torch.numpy(), [10.0, 90.0, 180.0], atol=1e-12)


# ----------------------------------------------------------------------------- SR
def test_success_rate() -> None:
    values = np.array([0.0, 0.019999, 0.02, 0.5, np.nan])
    assert success_rate(values) == pytest.approx(2 / 5)  # strict: 0.02 fails; NaN fails
    assert success_rate(values, threshold=0.6) == pytest.approx(4 / 5)
    assert success_rate(torch.tensor([0.01, 0.03])) == 0.5
    assert success_rate([0.001]) == 1.0
    assert isinstance(success_rate(values), float)
    with pytest.raises(ValueError, match="no samples"):
        success_rate(np.array([]))
