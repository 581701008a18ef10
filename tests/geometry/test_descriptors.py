"""Shape descriptors and the signed principal frame: invariance and equivariance."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from assemlm.geometry.descriptors import shape_descriptor, signed_principal_frame
from assemlm.geometry.rotations import random_rotations


def skewed_cloud(rng: np.random.Generator) -> np.ndarray:
    """Distinct spreads and third moments along every axis (a well-defined frame)."""
    return rng.gamma(2.0, 1.0, size=(300, 3)) * [0.5, 0.3, 0.1]


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=30, deadline=None)
def test_frame_rotates_with_the_cloud_and_descriptor_does_not_change(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cloud = skewed_cloud(rng)
    Q, shift = random_rotations(rng), rng.normal(size=3)
    moved = cloud @ Q.T + shift
    frame = signed_principal_frame(cloud)
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(frame) - 1) < 1e-12
    np.testing.assert_allclose(signed_principal_frame(moved), Q @ frame, atol=1e-8)
    np.testing.assert_allclose(shape_descriptor(moved), shape_descriptor(cloud), atol=1e-9)


def test_descriptor_by_hand():
    """Four points on the x axis at -1, -1, -1, 3: spread sqrt(3), third moment (mean x^3 = 6)."""
    cloud = np.array([[-1.0, 0, 0], [-1, 0, 0], [-1, 0, 0], [3, 0, 0]])
    d = shape_descriptor(cloud)
    assert abs(d[0] - np.sqrt(3)) < 1e-12
    assert abs(d[3] - np.cbrt(6.0)) < 1e-12
    np.testing.assert_allclose(signed_principal_frame(cloud)[:, 0], [1, 0, 0], atol=1e-12)
    assert abs(d[-1] - 3.0) < 1e-12  # the largest distance to the centroid
