"""Nearest-neighbour distances between point sets (canonical units)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def min_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Smallest Euclidean distance between any point of ``p`` (N, 3) and any of ``q`` (M, 3)."""
    d, _ = cKDTree(np.asarray(q, dtype=np.float64)).query(np.asarray(p, dtype=np.float64), k=1)
    return float(np.min(d))


def min_distance_matrix(clouds: list[np.ndarray]) -> np.ndarray:
    """(K, K) symmetric matrix of :func:`min_distance` between K clouds; zero diagonal."""
    k = len(clouds)
    trees = [cKDTree(np.asarray(c, dtype=np.float64)) for c in clouds]
    out = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1, k):
            d, _ = trees[j].query(clouds[i], k=1)
            out[i, j] = out[j, i] = float(np.min(d))
    return out
