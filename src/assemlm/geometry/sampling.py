"""Surface sampling and farthest point sampling (DESIGN 3.2). numpy; points are ``(N, 3)`` rows.

Farthest point sampling (FPS) here is the exact greedy algorithm: start at ``start_index``, then
repeatedly take the point farthest (Euclidean) from those already taken.

fpsample 1.0.2 note (checked against its source, ``src/bucket_fps/c_wrapper.cpp``): the fast
``bucket_fps_kdline_sampling`` builds its kd-tree by reordering the points in place and then
starts at ``points[start_idx]`` of the *reordered* array, so the ``start_idx`` it is given is
not the point it starts from, and the start differs between calls on the same input (the rest
of its sequence is exact FPS from wherever it started). Its list form of ``start_idx`` fails in
the wrapper, and the array form is "not implemented". :func:`farthest_point_sampling` works
around this: it orders the points so that the tree build leaves them in place
(:func:`_kdline_build_order`), translates ``start_index`` into that order, and checks the first
returned index; if the check ever fails it falls back to fpsample's vanilla ``fps_sampling``
(exact, honours ``start_idx``, about 3x slower than the workaround).
"""

from __future__ import annotations

import fpsample
import numpy as np
import trimesh

#: Height of fpsample's kd-line tree (bucket size ``2 ** h``); h = 7 suits 10,240 points.
KDLINE_HEIGHT = 7


# ----------------------------------------------------------------------------- surface samples
def sample_surface(mesh: trimesh.Trimesh, count: int, seed: int) -> np.ndarray:
    """``count`` area-weighted random points on the surface of ``mesh`` -> ``(count, 3)`` float64.

    Uses ``trimesh.sample.sample_surface(..., seed=seed)``: the same mesh and seed give the same
    points. Raises ``ValueError`` for ``count < 1`` or a mesh with no faces or zero area.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    if len(mesh.faces) == 0:
        raise ValueError("mesh has no faces")
    area = float(mesh.area)
    if not (np.isfinite(area) and area > 0):
        raise ValueError(f"mesh has zero (or non-finite) surface area: {area}")
    points, _ = trimesh.sample.sample_surface(mesh, int(count), seed=seed)
    return np.asarray(points, dtype=np.float64)


# ----------------------------------------------------------------------------- FPS
def _check_fps_args(points: np.ndarray, n: int, start_index: int) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points must have shape (N, 3) with N > 0, got {points.shape}")
    if not np.isfinite(points).all():
        raise ValueError("points contain NaN or inf")
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not 0 <= start_index < len(points):
        raise ValueError(f"start_index must be in [0, {len(points)}), got {start_index}")
    return points


def farthest_point_sampling_reference(points: np.ndarray, n: int, start_index: int = 0) -> np.ndarray:
    """Plain numpy FPS, ``O(n N)``, float64; ties go to the lowest index (``np.argmax``).

    ``points`` ``(N, 3)`` -> int64 ``(min(n, N),)`` indices in selection order, starting with
    ``start_index``. The ground truth for :func:`farthest_point_sampling`.
    """
    points = _check_fps_args(points, n, start_index)
    count = min(n, len(points))
    indices = np.empty(count, dtype=np.int64)
    indices[0] = start_index
    nearest_sq = np.full(len(points), np.inf)
    for i in range(1, count):
        diff = points - points[indices[i - 1]]
        np.minimum(nearest_sq, np.einsum("ij,ij->i", diff, diff), out=nearest_sq)
        indices[i] = int(np.argmax(nearest_sq))
    return indices


def _kdline_height(num_points: int) -> int:
    """fpsample needs ``1 <= h`` and ``2 ** h <= N``."""
    return max(1, min(KDLINE_HEIGHT, num_points.bit_length() - 1))


def _kdline_build_order(points32: np.ndarray, height: int) -> np.ndarray:
    """A permutation ``order`` such that fpsample's kd-line tree build (``KDTreeBase.h``:
    split the widest float32 bounding-box side at the float32 mean of the node's points,
    ``<`` to the left, Hoare partition) finds ``points32[order]`` already partitioned at every
    node and so leaves it in place (an identity reorder). Mirrors its arithmetic exactly:
    float32 min/max, a sequential float32 sum, and its fallback split when one side is empty.
    """
    columns = np.ascontiguousarray(points32.T)  # (3, N): contiguous rows make min/max fast
    order = np.arange(len(points32))
    stack = [(0, len(points32), 0)]
    while stack:
        left, right, depth = stack.pop()
        count = right - left
        if depth == height or count == 1:
            continue
        node = columns[:, left:right]
        dim = int(np.argmax(node.max(axis=1) - node.min(axis=1)))
        values = node[dim]
        split = np.cumsum(values, dtype=np.float32)[-1] / np.float32(count)
        is_left = values < split
        n_left = int(np.count_nonzero(is_left))
        if n_left == 0:
            n_left = 1  # nothing below the mean: the tree splits off the first point
        elif n_left == count:
            n_left = count - 1  # everything below: it splits off the last point
        else:
            perm = np.argsort(~is_left, kind="stable")
            columns[:, left:right] = node[:, perm]
            order[left:right] = order[left:right][perm]
        stack.append((left + n_left, right, depth + 1))
        stack.append((left, left + n_left, depth + 1))
    return order


def farthest_point_sampling(points: np.ndarray, n: int, start_index: int = 0) -> np.ndarray:
    """Exact FPS with fpsample's QuickFPS (``bucket_fps_kdline_sampling``, h = 7).

    ``points`` ``(N, 3)`` -> int64 ``(n,)`` indices in selection order, the first being
    ``start_index``; all of ``arange(N)`` if ``n >= N``. Deterministic. Distances are computed
    in float32 (fpsample), so the result equals :func:`farthest_point_sampling_reference`
    except where two candidates tie to float32 precision (tie order also differs: the reference
    takes the lowest index). See the module docstring for the ``start_idx`` workaround.
    """
    points = _check_fps_args(points, n, start_index)
    n, start_index = int(n), int(start_index)
    if n >= len(points):
        return np.arange(len(points), dtype=np.int64)
    points32 = np.ascontiguousarray(points, dtype=np.float32)
    height = _kdline_height(len(points))
    order = _kdline_build_order(points32, height)
    position = int(np.flatnonzero(order == start_index)[0])
    picked = fpsample.bucket_fps_kdline_sampling(points32[order], n, h=height, start_idx=position)
    indices = order[np.asarray(picked, dtype=np.int64)]
    if indices[0] != start_index:  # the build did not match: use the slower exact sampler
        indices = fpsample.fps_sampling(points32, n, start_idx=start_index)
    return np.asarray(indices, dtype=np.int64)


def fps_points(points: np.ndarray, n: int, start_index: int = 0) -> np.ndarray:
    """``points[farthest_point_sampling(points, n, start_index)]``: ``(min(n, N), 3)`` float64."""
    points = np.asarray(points, dtype=np.float64)
    return points[farthest_point_sampling(points, n, start_index)]
