"""Principal axes, a signed principal-axes frame and rotation-invariant shape descriptors of a
point cloud.

The axes also orient :mod:`assemlm.geometry.symmetry`'s candidate rotations. The frame and
descriptors serve the ``nearest-neighbours`` baseline: a step's offset is looked up among the
training steps with the most similar clouds, expressed in each fixed cloud's own frame.
Units: canonical; rows are points.
"""

from __future__ import annotations

import numpy as np

#: Quantiles of the distances to the centroid in :func:`shape_descriptor`.
RADIAL_QUANTILES = np.linspace(0.1, 1.0, 10)
#: Where :func:`shape_descriptor` keeps the cube roots of the third moments (the entries that
#: depend on the signed frame; the others are invariant to reflections too).
THIRD_MOMENTS = slice(3, 6)


def principal_axes(points: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation whose columns are the principal axes of ``points (N, 3)``
    (eigenvectors of the centred scatter matrix, ascending eigenvalues; no sign convention)."""
    centred = np.asarray(points, dtype=np.float64) - np.mean(points, axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return axes


def signed_principal_frame(points: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation whose columns are the principal axes of ``points (N, 3)`` by
    decreasing spread, the first two signed so the third moment along them is >= 0, the third
    their cross product. Rotating the cloud by ``Q`` gives ``Q @ frame`` wherever the
    spreads and those moments are distinct (elsewhere the frame is arbitrary: the cloud
    is symmetric or nearly so)."""
    centred = np.asarray(points, dtype=np.float64) - np.mean(points, axis=0)
    axes = principal_axes(points)[:, ::-1].copy()
    for i in range(2):
        if np.sum((centred @ axes[:, i]) ** 3) < 0:
            axes[:, i] *= -1
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return axes


def shape_descriptor(points: np.ndarray, frame: np.ndarray | None = None) -> np.ndarray:
    """``(16,)`` rotation- and translation-invariant numbers of ``points (N, 3)``: the spread
    along the principal axes (standard deviations), the cube roots of the third moments
    along them (signed frame), and :data:`RADIAL_QUANTILES` of the distances to the centroid.
    ``frame``: the cloud's :func:`signed_principal_frame` where the caller has it already."""
    points = np.asarray(points, dtype=np.float64)
    centred = points - points.mean(axis=0)
    local = centred @ (signed_principal_frame(points) if frame is None else frame)
    spread = local.std(axis=0)
    skew = np.cbrt(np.mean(local**3, axis=0))
    radii = np.quantile(np.linalg.norm(centred, axis=1), RADIAL_QUANTILES)
    return np.concatenate([spread, skew, radii])
