"""9D pose layout [t, R[:, 0], R[:, 1]], Gram-Schmidt back, homogeneous matrices."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9, to_homogeneous
from assemlm.geometry.rotations import random_rotations

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)
FAST = settings(max_examples=50, deadline=None)


def test_pose9_layout_is_translation_then_first_two_columns() -> None:
    R = np.arange(9.0).reshape(3, 3)  # R[i, j] = 3 i + j: columns are (0, 3, 6), (1, 4, 7)
    t = np.array([10.0, 20.0, 30.0])
    np.testing.assert_array_equal(pose9_from_rt(R, t), [10, 20, 30, 0, 3, 6, 1, 4, 7])


@FAST
@given(seed=SEEDS)
def test_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R, t = random_rotations(rng), rng.uniform(-1, 1, 3)
    R2, t2 = rt_from_pose9(pose9_from_rt(R, t))
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_array_equal(t2, t)


def test_batched_broadcast_and_torch_numpy_agree() -> None:
    rng = np.random.default_rng(0)
    R, t = random_rotations(rng, 6).reshape(2, 3, 3, 3), rng.standard_normal((2, 3, 3))
    p = pose9_from_rt(R, t)
    assert isinstance(p, np.ndarray) and p.shape == (2, 3, 9)
    np.testing.assert_array_equal(p[1, 2], pose9_from_rt(R[1, 2], t[1, 2]))
    p_t = pose9_from_rt(torch.from_numpy(R), torch.from_numpy(t))
    assert isinstance(p_t, torch.Tensor)
    np.testing.assert_array_equal(p_t.numpy(), p)
    R2, t2 = rt_from_pose9(p_t)
    assert isinstance(R2, torch.Tensor) and R2.shape == (2, 3, 3, 3) and t2.shape == (2, 3, 3)
    np.testing.assert_allclose(R2.numpy(), R, atol=1e-12)
    # One rotation, a batch of translations.
    assert pose9_from_rt(R[0, 0], t.reshape(6, 3)).shape == (6, 9)


def test_rt_from_pose9_orthonormalizes_a_noisy_pose() -> None:
    rng = np.random.default_rng(1)
    p = pose9_from_rt(random_rotations(rng, 20), rng.standard_normal((20, 3)))
    p[:, 3:] += rng.uniform(-0.005, 0.005, (20, 6))  # as after quantization
    R, _ = rt_from_pose9(p)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_to_homogeneous_acts_like_x_rT_plus_t() -> None:
    rng = np.random.default_rng(2)
    R, t = random_rotations(rng, 4), rng.standard_normal((4, 3))
    T = to_homogeneous(R, t)
    assert T.shape == (4, 4, 4)
    np.testing.assert_array_equal(T[:, 3], np.broadcast_to([0, 0, 0, 1], (4, 4)))
    X = rng.standard_normal((4, 10, 3))
    X_h = np.concatenate([X, np.ones((4, 10, 1))], axis=-1)
    moved = (X_h @ np.swapaxes(T, -1, -2))[..., :3]
    np.testing.assert_allclose(moved, X @ np.swapaxes(R, -1, -2) + t[:, None, :], atol=1e-12)
    T_t = to_homogeneous(torch.from_numpy(R), torch.from_numpy(t))
    np.testing.assert_array_equal(T_t.numpy(), T)
    assert to_homogeneous(R[0], t[0]).shape == (4, 4)


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 9\)"):
        rt_from_pose9(np.zeros(8))
    with pytest.raises(ValueError, match="R must"):
        pose9_from_rt(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="t must"):
        to_homogeneous(np.eye(3), np.zeros(4))
