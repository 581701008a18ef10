"""Surface sampling and farthest point sampling (DESIGN 3.2)."""

from __future__ import annotations

import fpsample
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from assemlm.geometry import sampling
from assemlm.geometry.sampling import (
    farthest_point_sampling,
    farthest_point_sampling_reference,
    fps_points,
    sample_surface,
)

FAST = settings(max_examples=50, deadline=None)


# ----------------------------------------------------------------------------- sample_surface
def test_sample_surface_shape_determinism_and_on_surface() -> None:
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    a = sample_surface(box, 500, seed=3)
    assert a.shape == (500, 3) and a.dtype == np.float64
    np.testing.assert_array_equal(a, sample_surface(box, 500, seed=3))
    assert not np.allclose(a, sample_surface(box, 500, seed=4))
    # Every sample lies on a face of the unit box: its largest |coordinate| is 0.5.
    np.testing.assert_allclose(np.abs(a).max(axis=1), 0.5, atol=1e-12)


def test_sample_surface_is_area_weighted() -> None:
    """A 4 x 1 x 1 box: the four long faces hold 16 / 18 of the area."""
    box = trimesh.creation.box(extents=(4.0, 1.0, 1.0))
    points = sample_surface(box, 20_000, seed=0)
    on_end_caps = np.isclose(np.abs(points[:, 0]), 2.0, atol=1e-12)
    assert on_end_caps.mean() == pytest.approx(2 / 18, abs=0.01)


def test_sample_surface_rejects_empty_and_flat_meshes() -> None:
    with pytest.raises(ValueError, match="no faces"):
        sample_surface(trimesh.Trimesh(vertices=np.zeros((3, 3)), faces=np.zeros((0, 3), dtype=int)), 10, 0)
    degenerate = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], faces=[[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="zero"):
        sample_surface(degenerate, 10, 0)
    with pytest.raises(ValueError, match="count"):
        sample_surface(trimesh.creation.box(), 0, 0)


# ----------------------------------------------------------------------------- FPS
def random_cloud(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, 3)) * rng.uniform(0.05, 2.0, size=3)


@pytest.mark.parametrize(
    ("num_points", "n", "start_index"),
    [(10_240, 1024, 0), (10_240, 1024, 6_001), (3_000, 256, 2_999), (200, 64, 17), (33, 10, 0), (2, 1, 1)],
)
def test_fast_fps_equals_the_reference(num_points: int, n: int, start_index: int) -> None:
    """On generic (tie-free) clouds the fpsample path gives exactly the reference's sequence,
    starting at ``start_index``. (Seeded clouds: float32 near-ties, where the two may legitimately
    differ, do not occur in these.)"""
    points = random_cloud(num_points + n, num_points)
    fast = farthest_point_sampling(points, n, start_index)
    assert fast.dtype == np.int64 and fast.shape == (n,)
    assert fast[0] == start_index
    np.testing.assert_array_equal(fast, farthest_point_sampling_reference(points, n, start_index))


def test_fast_path_really_starts_where_asked(monkeypatch: pytest.MonkeyPatch) -> None:
    """fpsample 1.0.2 starts ``bucket_fps_kdline_sampling`` at the ``start_idx``-th point of its
    kd-tree reordering, not of the input; our pre-ordering makes that the same point, so the
    slow fallback (vanilla ``fps_sampling``) is not needed on ordinary clouds."""
    points = random_cloud(0, 5_000)
    raw = fpsample.bucket_fps_kdline_sampling(points, 16, h=7, start_idx=0)
    assert raw[0] != 0, "fpsample now honours start_idx: the pre-ordering workaround can go"

    def no_fallback(*args: object, **kwargs: object) -> None:
        raise AssertionError("fell back to fps_sampling")

    monkeypatch.setattr(sampling.fpsample, "fps_sampling", no_fallback)
    for seed in range(5):
        cloud = random_cloud(seed, 2_000 + 37 * seed)
        for start in (0, 1, 999, len(cloud) - 1):
            assert farthest_point_sampling(cloud, 128, start)[0] == start


def test_fallback_is_exact_when_the_preorder_is_wrong(monkeypatch: pytest.MonkeyPatch) -> None:
    """If the pre-ordering ever stops matching fpsample's tree, the result is still exact FPS."""
    monkeypatch.setattr(sampling, "_kdline_build_order", lambda p, h: np.arange(len(p))[::-1].copy())
    points = random_cloud(1, 3_000)
    for start in (0, 1234):
        np.testing.assert_array_equal(
            farthest_point_sampling(points, 200, start),
            farthest_point_sampling_reference(points, 200, start),
        )


def is_greedy_farthest(points: np.ndarray, indices: np.ndarray, rtol: float) -> bool:
    """Each pick is (to ``rtol``) a farthest point from the picks before it."""
    nearest = np.full(len(points), np.inf)
    for previous, current in zip(indices[:-1], indices[1:]):
        nearest = np.minimum(nearest, np.sum((points - points[previous]) ** 2, axis=1))
        if nearest[current] < nearest.max() * (1 - rtol):
            return False
    return True


def test_fps_with_exact_ties_is_still_greedy_farthest() -> None:
    """A regular grid is full of exact ties, broken differently by fpsample (bucket order) and
    the reference (lowest index); both must still be valid FPS sequences."""
    axis = np.linspace(0.0, 1.0, 12)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    fast = farthest_point_sampling(grid, 150, 0)
    ref = farthest_point_sampling_reference(grid, 150, 0)
    assert len(set(fast.tolist())) == 150
    assert is_greedy_farthest(grid, fast, rtol=1e-6)
    assert is_greedy_farthest(grid, ref, rtol=1e-12)  # distances summed in another order
    assert not is_greedy_farthest(grid, np.arange(150), rtol=1e-6)  # the check can fail


@FAST
@given(seed=st.integers(0, 2**32 - 1), num_points=st.integers(2, 400), n=st.integers(1, 120))
def test_fps_properties(seed: int, num_points: int, n: int) -> None:
    """Unique indices; covering radius and minimum spacing equal the reference's to 1e-6
    (the float32 distance rounding of fpsample); all indices when n >= N."""
    points = random_cloud(seed, num_points)
    start = seed % num_points
    fast = farthest_point_sampling(points, n, start)
    ref = farthest_point_sampling_reference(points, n, start)
    if n >= num_points:
        np.testing.assert_array_equal(fast, np.arange(num_points))
        return
    assert fast[0] == start and len(np.unique(fast)) == n
    assert is_greedy_farthest(points, fast, rtol=1e-5)
    cover_fast = cKDTree(points[fast]).query(points)[0].max()
    cover_ref = cKDTree(points[ref]).query(points)[0].max()
    assert cover_fast == pytest.approx(cover_ref, rel=1e-6, abs=1e-12)


def test_fps_deterministic_and_helpers() -> None:
    points = random_cloud(2, 4_000)
    a = farthest_point_sampling(points, 300)
    np.testing.assert_array_equal(a, farthest_point_sampling(points.copy(), 300))
    np.testing.assert_array_equal(fps_points(points, 300), points[a])
    np.testing.assert_array_equal(farthest_point_sampling(points[:50], 50), np.arange(50))
    assert fps_points(points[:50], 80).shape == (50, 3)


def test_fps_argument_errors() -> None:
    points = random_cloud(3, 20)
    with pytest.raises(ValueError, match="start_index"):
        farthest_point_sampling(points, 5, start_index=20)
    with pytest.raises(ValueError, match="n must"):
        farthest_point_sampling(points, 0)
    with pytest.raises(ValueError, match="shape"):
        farthest_point_sampling(points[:, :2], 5)
    bad = points.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        farthest_point_sampling_reference(bad, 5)
