"""Self-symmetries of clouds (rotations; with ``improper``, mirrors too) and the translation floor they set (hand-computed)."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.geometry.rotations import axis_angle_to_matrix, random_rotations
from assemlm.geometry.symmetry import (
    candidate_rotations,
    fixed_directions,
    projected_translation,
    self_symmetries,
    translation_floor,
)


def box_surface(sides: tuple[float, float, float], per_side: int = 9) -> np.ndarray:
    """A regular grid on the six faces of a centred box: exactly symmetric under its three
    half-turns (and nothing else for distinct sides)."""
    g = np.linspace(-0.5, 0.5, per_side)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    faces = []
    for axis in range(3):
        for sign in (-0.5, 0.5):
            face = np.zeros((len(u), 3))
            others = [i for i in range(3) if i != axis]
            face[:, axis], face[:, others[0]], face[:, others[1]] = sign, u, v
            faces.append(face)
    return np.unique(np.concatenate(faces), axis=0) * np.asarray(sides)


def hexagonal_pyramid(rings: int = 6) -> np.ndarray:
    """Six-fold symmetric about z, not up-down symmetric: a hexagonal base, rings towards an apex."""
    angles = np.arange(6) * np.pi / 3
    pts = [np.array([0.0, 0.0, 0.6])]
    for r in np.linspace(0.1, 1.0, rings):
        for a in angles:
            for s in np.linspace(0, 1, 4, endpoint=False):  # along each hexagon edge
                p = (1 - s) * np.array([np.cos(a), np.sin(a)]) + s * np.array([np.cos(a + np.pi / 3), np.sin(a + np.pi / 3)])
                pts.append(np.array([*(r * p), 0.6 * (1 - r)]))
    return np.asarray(pts)


def _step(fixed: np.ndarray, offset: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """One step whose moving part's centroid sits at ``offset`` from the fixed centroid, in a
    random fixed frame (the label carried exactly)."""
    Q = random_rotations(rng)
    fixed_in = (fixed - fixed.mean(axis=0)) @ Q.T
    moving = rng.normal(size=(30, 3)) * 0.05
    moving -= moving.mean(axis=0)
    R = random_rotations(rng)
    t = Q @ offset  # the moving centroid (0) goes to the fixed centroid (0) + Q offset
    return fixed_in[None], moving[None], R[None], t[None]


def test_candidates_are_rotations_and_start_with_the_identity():
    Q = candidate_rotations(np.random.default_rng(0).normal(size=(40, 3)))
    np.testing.assert_allclose(Q[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", Q, Q), np.broadcast_to(np.eye(3), Q.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(Q), 1.0, atol=1e-12)


def test_fixed_directions_by_hand():
    assert fixed_directions(np.eye(3)[None]).shape == (3, 3)
    turn_z = axis_angle_to_matrix(np.array([0.0, 0, 1]), np.pi)
    line = fixed_directions(np.stack([np.eye(3), turn_z]))
    np.testing.assert_allclose(np.abs(line), [[0, 0, 1]], atol=1e-12)
    turn_x = axis_angle_to_matrix(np.array([1.0, 0, 0]), np.pi)
    assert fixed_directions(np.stack([turn_z, turn_x])).shape == (0, 3)


def test_box_hides_every_offset():
    """A box with three different sides has its three half-turns: no offset direction survives."""
    box = box_surface((1.0, 0.6, 0.3))
    assert len(self_symmetries(box)) == 4
    rng = np.random.default_rng(1)
    offset = np.array([0.2, -0.1, 0.3])
    step = _step(box, offset, rng)
    assert translation_floor(*step)[0] == pytest.approx(np.linalg.norm(offset) / np.sqrt(3))


def test_asymmetric_cloud_hides_nothing():
    cloud = np.random.default_rng(2).normal(size=(200, 3)) * [0.5, 0.3, 0.1]
    assert len(self_symmetries(cloud)) == 1
    step = _step(cloud, np.array([0.2, -0.1, 0.3]), np.random.default_rng(3))
    np.testing.assert_allclose(projected_translation(*step), step[3], atol=1e-12)
    assert translation_floor(*step)[0] == pytest.approx(0.0, abs=1e-12)


def test_pyramid_keeps_the_axial_part_in_any_frame():
    """Six-fold turns about z fix the z direction only: the floor is the offset's part
    perpendicular to z, whatever the input frame."""
    pyramid = hexagonal_pyramid()
    symmetries = self_symmetries(pyramid)
    assert len(symmetries) >= 6  # the six turns, and near-turns at the sampling resolution
    np.testing.assert_allclose(np.abs(fixed_directions(symmetries)), [[0, 0, 1]], atol=1e-9)
    offset = np.array([0.3, 0.0, -0.4])
    for seed in range(3):
        assert translation_floor(*_step(pyramid, offset, np.random.default_rng(seed)))[0] == pytest.approx(0.3 / np.sqrt(3))


def mirrored_cloud(seed: int = 5) -> np.ndarray:
    """A generic cloud and its mirror image across z = 0: symmetric under that reflection
    only (no rotation but the identity maps it onto itself)."""
    half = np.random.default_rng(seed).normal(size=(80, 3)) * [0.5, 0.3, 0.2] + [0.0, 0.0, 0.3]
    return np.concatenate([half, half * [1.0, 1.0, -1.0]])


def test_a_mirror_hides_the_normal_part_only_for_reflection_equivariant_methods():
    """Rotations alone see no symmetry; with improper ones the reflection across z = 0 is
    found and the floor is the offset's z part, in any input frame."""
    cloud = mirrored_cloud()
    assert len(self_symmetries(cloud)) == 1
    mirrors = self_symmetries(cloud, improper=True)
    assert len(mirrors) == 2
    np.testing.assert_allclose(mirrors[1], np.diag([1.0, 1.0, -1.0]), atol=1e-9)
    offset = np.array([0.2, -0.1, 0.3])
    for seed in range(3):
        step = _step(cloud, offset, np.random.default_rng(seed))
        assert translation_floor(*step)[0] == pytest.approx(0.0, abs=1e-12)
        assert translation_floor(*step, improper=True)[0] == pytest.approx(0.3 / np.sqrt(3))


def test_mirrors_that_fix_no_new_direction_leave_the_floor_unchanged():
    """A box's mirrors (and its inversion) and a hexagonal pyramid's vertical mirrors hide nothing their
    rotations did not: the improper floor equals the proper one there."""
    box = box_surface((1.0, 0.6, 0.3))
    assert len(self_symmetries(box, improper=True)) == 8
    rng = np.random.default_rng(6)
    for cloud in (box, hexagonal_pyramid()):
        step = _step(cloud, rng.normal(size=3) * 0.3, rng)
        assert translation_floor(*step, improper=True)[0] == pytest.approx(translation_floor(*step)[0], abs=1e-12)


def test_floor_never_exceeds_identity_error():
    rng = np.random.default_rng(4)
    for cloud in (box_surface((1.0, 1.0, 0.2)), hexagonal_pyramid(), rng.normal(size=(100, 3)), mirrored_cloud()):
        step = _step(cloud, rng.normal(size=3) * 0.3, rng)
        identity_error = np.linalg.norm(step[3]) / np.sqrt(3)
        proper, improper = translation_floor(*step)[0], translation_floor(*step, improper=True)[0]
        assert proper <= improper + 1e-12 <= identity_error + 2e-12


def test_bad_cloud_is_an_error():
    with pytest.raises(ValueError, match="points must be"):
        self_symmetries(np.zeros((5, 2)))
