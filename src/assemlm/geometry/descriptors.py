"""Rotation-invariant shape descriptors and a signed principal-axes frame of a point cloud.

Used by the ``nearest-neighbours`` baseline: a step's offset is looked up among the
training steps with the most similar clouds, expressed in each fixed cloud's own frame.
Units: canonical; rows are points.
"""

from __future__ import annotations

import numpy as np

#: Quantiles of the distances to the centroid in :func:`shape_descriptor`.
RADIAL_QUANTILES = np.linspace(0.1, 1.0, 10)


def signed_principal_frame(points: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation whose columns are the principal axes of ``points (N, 3)`` by
    decreasing spread, the first two signed so the third moment along them is >= 0, the third
    their cross product. Rotating the cloud by ``Q`` gives ``Q @ frame`` wherever the
    spreads and those moments are distinct (elsewhere the frame is arbitrary: the cloud
    is symmetric or nearly so)."""
    centred = np.asarray(points, dtype=np.float64) - np.mean(points, axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    axes = axes[:, ::-1].copy()
    for i in range(2):
        if np.sum((centred @ axes[:, i]) ** 3) < 0:
            axes[:, i] *= -1
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return axes


def shape_descriptor(points: np.ndarray) -> np.ndarray:
    """``(16,)`` rotation- and translation-invariant numbers of ``points (N, 3)``: the spread
    along the principal axes (standard deviations), the cube roots of the third moments
    along them (signed frame), and :data:`RADIAL_QUANTILES` of the distances to the centroid."""
    points = np.asarray(points, dtype=np.float64)
    centred = points - points.mean(axis=0)
    local = centred @ signed_principal_frame(points)
    spread = local.std(axis=0)
    skew = np.cbrt(np.mean(local**3, axis=0))
    radii = np.quantile(np.linalg.norm(centred, axis=1), RADIAL_QUANTILES)
    return np.concatenate([spread, skew, radii])
