"""The warm-up training items: rotation and stretch augmentation keep the labels exact."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.geometry.perturb import rotate_inputs
from assemlm.geometry.pose import rt_from_pose9
from assemlm.geometry.rotations import random_rotations
from assemlm.training.warmup import PoseDataset, PosePairs, augmentation_rotations

ASSEMBLED = 10  # the fixed cloud's first points are where the moving part's lie when assembled


def pairs(seed: int = 0, steps: int = 3) -> PosePairs:
    """Steps whose fixed cloud contains the assembled moving cloud: ``moving @ R.T + t ==
    fixed[:ASSEMBLED]``."""
    rng = np.random.default_rng(seed)
    fixed = rng.normal(size=(steps, 30, 3))
    R = random_rotations(rng, steps)
    t = rng.normal(size=(steps, 3))
    moving = np.einsum("bnx,bxy->bny", fixed[:, :ASSEMBLED] - t[:, None], R)
    return PosePairs(np.array([f"o{i}" for i in range(steps)]), fixed.astype(np.float32),
                     moving.astype(np.float32), R, t)


def placed_and_fixed(item: dict) -> tuple[np.ndarray, np.ndarray]:
    """The item's moving cloud placed by its label, and its fixed cloud (float64)."""
    R, t = (a.numpy() for a in rt_from_pose9(item["pose9"].double()))
    return item["moving"].double().numpy() @ R.T + t, item["fixed"].double().numpy()


def distances(X: np.ndarray) -> np.ndarray:
    return np.linalg.norm(X[:, None] - X[None], axis=-1)


@pytest.mark.parametrize("augment", ["so3", "yaw", "none"])
@pytest.mark.parametrize("stretch", [0.0, 0.3])
def test_every_item_label_places_the_moving_cloud_exactly(augment: str, stretch: float):
    data = PoseDataset(pairs(), augment, seed=4, stretch=stretch)
    for epoch in range(2):
        data.set_epoch(epoch)
        for i in range(len(data)):
            placed, fixed = placed_and_fixed(data[i])
            np.testing.assert_allclose(placed, fixed[:ASSEMBLED], atol=2e-5)


def test_stretch_deforms_the_shapes_and_rotations_do_not():
    source = pairs()
    rigid, stretched = PoseDataset(source, "so3", seed=4), PoseDataset(source, "so3", seed=4, stretch=0.3)
    before = distances(source.fixed[0].astype(np.float64))
    np.testing.assert_allclose(distances(rigid[0]["fixed"].double().numpy()), before, atol=2e-5)
    change = np.abs(distances(stretched[0]["fixed"].double().numpy()) - before).max()
    assert change > 1e-2
    assert change < (np.exp(0.3) - 1) * before.max() + 1e-5


def test_stretch_is_reproducible_per_epoch_and_index():
    a, b = PoseDataset(pairs(), "so3", seed=4, stretch=0.3), PoseDataset(pairs(), "so3", seed=4, stretch=0.3)
    for key in ("fixed", "moving", "pose9"):
        assert (a[1][key] == b[1][key]).all()
    b.set_epoch(1)
    assert not (a[1]["fixed"] == b[1]["fixed"]).all()


def test_without_stretch_the_items_are_the_rotation_augmentation_alone():
    """stretch 0 draws nothing more: runs recorded before the option give the same items."""
    source, i = pairs(), 2
    item = PoseDataset(source, "so3", seed=4)[i]
    A, B = augmentation_rotations("so3", np.random.default_rng([4, 0, i]))
    X_f, X_m, _, _ = rotate_inputs(source.fixed[i], source.moving[i], source.R[i], source.t[i], A, B)
    assert (item["fixed"].numpy() == X_f.astype(np.float32)).all()
    assert (item["moving"].numpy() == X_m.astype(np.float32)).all()
