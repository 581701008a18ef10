"""The warm-up training items: the rotation augmentation keeps the labels exact and carries the
moving parts' rotation classes."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.geometry.metrics import chamfer_sq
from assemlm.geometry.perturb import rotate_inputs
from assemlm.geometry.pose import rt_from_pose9
from assemlm.geometry.rotations import random_rotations
from assemlm.geometry.symmetry import symmetric_label
from assemlm.training.warmup import PoseDataset, PosePairs, augmentation_rotations, moving_classes

ASSEMBLED = 10  # the fixed cloud's first points are where the moving part's lie when assembled


def pairs(seed: int = 0, steps: int = 3) -> PosePairs:
    """Steps whose fixed cloud contains the assembled moving cloud: ``moving @ R.T + t ==
    fixed[:ASSEMBLED]``."""
    rng = np.random.default_rng(seed)
    fixed = rng.normal(size=(steps, 30, 3))
    R = random_rotations(rng, steps)
    t = rng.normal(size=(steps, 3))
    moving = np.einsum("bnx,bxy->bny", fixed[:, :ASSEMBLED] - t[:, None], R)
    return PosePairs(
        np.array([f"o{i}" for i in range(steps)]), fixed.astype(np.float32), moving.astype(np.float32), R, t
    )


def placed_and_fixed(item: dict) -> tuple[np.ndarray, np.ndarray]:
    """The item's moving cloud placed by its label, and its fixed cloud (float64)."""
    R, t = (a.numpy() for a in rt_from_pose9(item["pose9"].double()))
    return item["moving"].double().numpy() @ R.T + t, item["fixed"].double().numpy()


def distances(X: np.ndarray) -> np.ndarray:
    return np.linalg.norm(X[:, None] - X[None], axis=-1)


@pytest.mark.parametrize("augment", ["so3", "yaw", "none"])
def test_every_item_label_places_the_moving_cloud_exactly(augment: str):
    data = PoseDataset(pairs(), augment, seed=4)
    for epoch in range(2):
        data.set_epoch(epoch)
        for i in range(len(data)):
            placed, fixed = placed_and_fixed(data[i])
            np.testing.assert_allclose(placed, fixed[:ASSEMBLED], atol=2e-5)


def test_rotations_keep_the_shapes_and_are_reproducible_per_epoch_and_index():
    source = pairs()
    a, b = PoseDataset(source, "so3", seed=4), PoseDataset(source, "so3", seed=4)
    np.testing.assert_allclose(
        distances(a[0]["fixed"].double().numpy()), distances(source.fixed[0].astype(np.float64)), atol=2e-5
    )
    for key in ("fixed", "moving", "pose9"):
        assert (a[1][key] == b[1][key]).all()
    b.set_epoch(1)
    assert not (a[1]["fixed"] == b[1]["fixed"]).all()


def test_the_items_are_the_rotation_augmentation_alone():
    source, i = pairs(), 2
    item = PoseDataset(source, "so3", seed=4)[i]
    A, B = augmentation_rotations("so3", np.random.default_rng([4, 0, i]))
    X_f, X_m, _, _ = rotate_inputs(source.fixed[i], source.moving[i], source.R[i], source.t[i], A, B)
    assert (item["fixed"].numpy() == X_f.astype(np.float32)).all()
    assert (item["moving"].numpy() == X_m.astype(np.float32)).all()


def test_the_rotation_classes_follow_the_moving_cloud_into_its_rotated_frame():
    """A box-shaped moving part: each item's classes are the half-turns of its rotated cloud
    (they map it onto itself), and the label's class members all place it on the same points."""
    g = np.linspace(-0.5, 0.5, 5)
    box = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3) * [0.6, 0.3, 0.15] + 0.2
    rng = np.random.default_rng(1)
    R, t = random_rotations(rng), rng.normal(size=3)
    source = PosePairs(
        np.array(["box"]), (box @ R.T + t)[None].astype(np.float32), box[None].astype(np.float32), R[None], t[None]
    )
    item = PoseDataset(source, "so3", seed=2, classes=moving_classes(source, progress=False))[0]
    moving, classes = item["moving"].double().numpy(), item["classes"].double().numpy()
    assert classes.shape == (4, 3, 3)
    centred = moving - moving.mean(axis=0)
    for Q in classes:
        assert chamfer_sq(centred @ Q.T, centred) < 1e-9
    R_item, t_item = (a.numpy() for a in rt_from_pose9(item["pose9"].double()))
    for Q in classes:
        R_s, t_s = symmetric_label(
            R_item[None], t_item[None], moving.mean(axis=0)[None], classes[None], (R_item @ Q)[None]
        )
        assert chamfer_sq(moving @ R_s[0].T + t_s[0], moving @ R_item.T + t_item) < 1e-9
