"""Canonical frame (DESIGN 3.1) and nearest-neighbour distances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assemlm.geometry.distances import min_distance, min_distance_matrix
from assemlm.geometry.frames import Y_UP_TO_Z_UP, canonical_transform, up_rotation

FAST = settings(max_examples=50, deadline=None)


@FAST
@given(seed=st.integers(0, 2**32 - 1), up=st.sampled_from(["z", "y"]))
def test_canonical_frame_conventions(seed: int, up: str) -> None:
    rng = np.random.default_rng(seed)
    points = rng.uniform(-3, 7, size=(50, 3)) * rng.uniform(0.01, 100, size=3)
    transform = canonical_transform(points, up=up)
    canonical = transform.apply(points)
    lo, hi = canonical.min(axis=0), canonical.max(axis=0)
    assert (hi - lo).max() == pytest.approx(1.0, abs=1e-12)  # longest box side is 1
    np.testing.assert_allclose((lo + hi)[:2] / 2, 0.0, atol=1e-12)  # box centre at x = y = 0
    assert lo[2] == pytest.approx(0.0, abs=1e-12)  # lowest point at z = 0
    # The 4x4 form does the same to homogeneous points.
    homogeneous = np.c_[points, np.ones(len(points))] @ transform.matrix().T
    np.testing.assert_allclose(homogeneous[:, :3], canonical, atol=1e-12)


def test_y_up_becomes_z_up() -> None:
    np.testing.assert_allclose(Y_UP_TO_Z_UP @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    assert np.linalg.det(Y_UP_TO_Z_UP) == pytest.approx(1.0)
    np.testing.assert_array_equal(up_rotation("z"), np.eye(3))
    # A tall y-up column stands along z after the transform.
    column = np.array([[0.0, 0.0, 0.0], [0.0, 10.0, 0.0], [1.0, 0.0, 1.0]])
    canonical = canonical_transform(column, up="y").apply(column)
    assert np.ptp(canonical[:, 2]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="up axis"):
        up_rotation("x")  # type: ignore[arg-type]


def test_scale_m() -> None:
    points = np.array([[0.0, 0.0, 0.0], [2.0, 0.5, 0.5]])  # longest side 2 source units
    transform = canonical_transform(points)
    assert transform.scale == 0.5
    assert transform.scale_m(0.001) == pytest.approx(0.002)  # millimetre source: 2 mm per unit


@pytest.mark.parametrize(
    "points", [np.zeros((0, 3)), np.zeros((4, 2)), np.ones((3, 3)), np.array([[0.0, np.nan, 0.0]])]
)
def test_canonical_rejects_bad_points(points: np.ndarray) -> None:
    with pytest.raises(ValueError):
        canonical_transform(points)


def test_min_distance_and_matrix_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    clouds = [rng.standard_normal((30, 3)) + offset for offset in ([0, 0, 0], [3, 0, 0], [0, 5, 0])]

    def brute(p: np.ndarray, q: np.ndarray) -> float:
        return float(np.sqrt(((p[:, None] - q[None]) ** 2).sum(-1)).min())

    assert min_distance(clouds[0], clouds[1]) == pytest.approx(brute(clouds[0], clouds[1]), rel=1e-12)
    matrix = min_distance_matrix(clouds)
    assert matrix.shape == (3, 3)
    np.testing.assert_array_equal(np.diag(matrix), 0.0)
    np.testing.assert_array_equal(matrix, matrix.T)
    for i in range(3):
        for j in range(3):
            if i != j:
                assert matrix[i, j] == pytest.approx(brute(clouds[i], clouds[j]), rel=1e-12)
    # With a cutoff: exact below it, inf from it on.
    cutoff = float(np.sort(matrix[np.triu_indices(3, 1)])[1]) + 1e-9  # between the 2nd and 3rd pair
    bounded = min_distance_matrix(clouds, cutoff=cutoff)
    np.testing.assert_array_equal(bounded == np.inf, matrix >= cutoff)
    np.testing.assert_array_equal(bounded[matrix < cutoff], matrix[matrix < cutoff])
