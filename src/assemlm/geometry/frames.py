"""Canonical object frame (DESIGN 3.1): z up, longest AABB side 1, box centre at x = y = 0, lowest
point at z = 0. Rows are points; ``X @ R.T`` rotates a cloud."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

UpAxis = Literal["z", "y"]

#: Rotation taking a y-up frame to z-up (+90 degrees about x): (0, 1, 0) -> (0, 0, 1).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def up_rotation(up: UpAxis) -> np.ndarray:
    """(3, 3) rotation that turns a frame with the given up axis into z-up."""
    if up == "z":
        return np.eye(3)
    if up == "y":
        return Y_UP_TO_Z_UP.copy()
    raise ValueError(f"unknown up axis {up!r}; allowed: 'z', 'y'")


@dataclass(frozen=True)
class CanonicalTransform:
    """Similarity ``canonical = (source @ rotation.T) * scale + offset``.

    ``scale`` is canonical units per source unit; ``offset`` is in canonical units.
    """

    rotation: np.ndarray  # (3, 3)
    scale: float
    offset: np.ndarray  # (3,)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) source points -> (N, 3) canonical points."""
        return (np.asarray(points, dtype=np.float64) @ self.rotation.T) * self.scale + self.offset

    def matrix(self) -> np.ndarray:
        """The (4, 4) homogeneous form, for ``trimesh.Trimesh.apply_transform``."""
        m = np.eye(4)
        m[:3, :3] = self.rotation * self.scale
        m[:3, 3] = self.offset
        return m

    def scale_m(self, metres_per_source_unit: float) -> float:
        """Metres per canonical unit, given the source's unit in metres."""
        return metres_per_source_unit / self.scale


def canonical_transform(points: np.ndarray, up: UpAxis = "z") -> CanonicalTransform:
    """The transform putting ``points`` (N, 3), all parts of one assembled object, in the
    canonical frame. Raises ``ValueError`` for empty, non-finite or zero-extent input."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"expected (N, 3) points with N > 0, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("points contain NaN or inf")
    rotation = up_rotation(up)
    upright = points @ rotation.T
    lo, hi = upright.min(axis=0), upright.max(axis=0)
    longest = float((hi - lo).max())
    if longest <= 0:
        raise ValueError("points have zero extent")
    scale = 1.0 / longest
    centre = (lo + hi) / 2
    offset = -scale * np.array([centre[0], centre[1], lo[2]])
    return CanonicalTransform(rotation=rotation, scale=scale, offset=offset)
