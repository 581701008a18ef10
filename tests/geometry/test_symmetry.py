"""Self-symmetries of clouds (rotations; with ``improper``, mirrors too), the translation floor they set, and the
rotation classes of symmetric moving parts with the symmetric error and loss (hand-computed)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from assemlm.geometry.losses import pose_loss
from assemlm.geometry.metrics import chamfer_sq, geodesic_error_deg, symmetric_geodesic_deg
from assemlm.geometry.pose import pose9_from_rt
from assemlm.geometry.rotations import axis_angle_to_matrix, random_rotations
from assemlm.geometry.symmetry import (
    candidate_rotations,
    fixed_directions,
    projected_translation,
    rotate_classes,
    rotation_classes,
    self_symmetries,
    symmetric_label,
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
                p = (1 - s) * np.array([np.cos(a), np.sin(a)]) + s * np.array(
                    [np.cos(a + np.pi / 3), np.sin(a + np.pi / 3)]
                )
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
        assert translation_floor(*_step(pyramid, offset, np.random.default_rng(seed)))[0] == pytest.approx(
            0.3 / np.sqrt(3)
        )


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


# ----------------------------------------------------------------------------- rotation classes
def _half_turns() -> np.ndarray:
    return np.stack([np.eye(3)] + [axis_angle_to_matrix(np.eye(3)[i], np.pi) for i in range(3)])


def _same_rotations(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the sets of rotations ``(S, 3, 3)`` are equal (order aside)."""
    return len(a) == len(b) and all(np.abs(b - q).max(axis=(1, 2)).min() < 1e-9 for q in a)


def test_a_box_moving_part_has_its_half_turns_as_class():
    box = box_surface((1.0, 0.6, 0.3)) + [0.4, -0.2, 0.1]  # off the origin: symmetries about the centroid
    classes = rotation_classes(np.stack([box, np.random.default_rng(1).normal(size=box.shape) * [0.5, 0.3, 0.1]]))
    assert classes.shape == (2, 4, 3, 3)
    assert _same_rotations(classes[0], _half_turns())
    # asymmetric: the identity, padded
    np.testing.assert_allclose(classes[1], np.tile(np.eye(3), (4, 1, 1)), atol=1e-12)


def test_the_class_of_a_rotated_cloud_is_the_conjugated_class():
    box = box_surface((1.0, 0.6, 0.3))
    B = random_rotations(np.random.default_rng(4))
    rotated = rotate_classes(rotation_classes(box[None]), B[None])[0]
    assert _same_rotations(rotated, rotation_classes((box @ B.T)[None])[0])


def test_symmetric_error_by_hand():
    """A box turned by a half-turn is assembled exactly: symmetric error 0 where the geodesic
    error is 180 degrees; a 30-degree turn about the box's long axis on top of a half-turn is
    30 degrees away from the class; an asymmetric part's symmetric error is its geodesic one."""
    rng = np.random.default_rng(7)
    R = random_rotations(rng, 3)
    classes = np.stack([_half_turns(), _half_turns(), np.tile(np.eye(3), (4, 1, 1))])
    turn = axis_angle_to_matrix(np.array([1.0, 0, 0]), np.pi)
    small = axis_angle_to_matrix(np.array([1.0, 0, 0]), np.radians(30))
    R_hat = np.stack([R[0] @ turn, R[1] @ turn @ small, R[2] @ turn])
    np.testing.assert_allclose(symmetric_geodesic_deg(R, classes, R_hat), [0.0, 30.0, 180.0], atol=1e-6)
    np.testing.assert_allclose(geodesic_error_deg(R, R_hat), [180.0, 150.0, 180.0], atol=1e-6)


def test_every_class_member_places_the_part_on_the_same_points():
    box = box_surface((1.0, 0.6, 0.3)) + [0.4, -0.2, 0.1]
    classes = rotation_classes(box[None])
    rng = np.random.default_rng(3)
    R, t = random_rotations(rng)[None], rng.normal(size=(1, 3))
    for s in range(classes.shape[1]):
        R_hat = R @ classes[:, s]
        R_s, t_s = symmetric_label(R, t, box.mean(axis=0)[None], classes, R_hat)
        np.testing.assert_allclose(R_s, R_hat, atol=1e-12)
        placed, reference = box @ R_s[0].T + t_s[0], box @ R[0].T + t[0]
        assert chamfer_sq(placed, reference) < 1e-20


def test_the_symmetric_loss_is_zero_at_any_member_and_the_plain_one_is_not():
    box = torch.from_numpy(box_surface((1.0, 0.6, 0.3)) + [0.4, -0.2, 0.1])
    classes = torch.from_numpy(rotation_classes(box[None].numpy()))
    rng = np.random.default_rng(5)
    R, t = torch.from_numpy(random_rotations(rng))[None], torch.from_numpy(rng.normal(size=(1, 3)))
    for s in range(1, 4):
        R_s, t_s = symmetric_label(R, t, box.mean(dim=0)[None], classes, R @ classes[:, s])
        pred, label = pose9_from_rt(R_s, t_s), pose9_from_rt(R, t)
        symmetric = pose_loss(pred, label, classes=classes, moving_centroid=box.mean(dim=0)[None])
        assert float(symmetric.total) < 1e-6
        assert float(pose_loss(pred, label).rotation) == pytest.approx(np.pi, abs=1e-6)
    with pytest.raises(ValueError, match="centroids"):
        pose_loss(pred, label, classes=classes)
