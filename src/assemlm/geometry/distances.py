"""Nearest-neighbour distances between point sets (canonical units)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def min_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Smallest Euclidean distance between any point of ``p`` (N, 3) and any of ``q`` (M, 3)."""
    d, _ = cKDTree(np.asarray(q, dtype=np.float64)).query(np.asarray(p, dtype=np.float64), k=1)
    return float(np.min(d))


def min_distance_matrix(clouds: list[np.ndarray], cutoff: float | None = None) -> np.ndarray:
    """(K, K) symmetric matrix of :func:`min_distance` between K clouds (each (N_i, 3));
    zero diagonal. With ``cutoff`` (canonical units), pairs at least ``cutoff`` apart read
    ``inf`` and the rest are exact; much faster for contact tests: pairs whose bounding boxes
    are ``cutoff`` apart are skipped, only points near the other box are queried, and the
    tree search is bounded."""
    k = len(clouds)
    clouds = [np.asarray(c, dtype=np.float64) for c in clouds]
    trees: dict[int, cKDTree] = {}

    def tree(j: int) -> cKDTree:  # built on first use: a cutoff skips most far pairs
        if j not in trees:
            trees[j] = cKDTree(clouds[j])
        return trees[j]

    lo = [c.min(axis=0) for c in clouds]
    hi = [c.max(axis=0) for c in clouds]
    out = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1, k):
            if cutoff is None:
                d, _ = tree(j).query(clouds[i], k=1)
            elif np.any(lo[j] - hi[i] >= cutoff) or np.any(lo[i] - hi[j] >= cutoff):
                d = np.inf  # the boxes are a cutoff apart along some axis
            else:
                near = np.all((clouds[i] > lo[j] - cutoff) & (clouds[i] < hi[j] + cutoff), axis=1)
                points = clouds[i][near]
                d, _ = tree(j).query(points, k=1, distance_upper_bound=cutoff) if len(points) else (np.inf, None)
            out[i, j] = out[j, i] = float(np.min(d))
    return out
