"""Inside or outside a closed surface that need not be a manifold: generalised winding numbers.

A closed triangle surface (every edge shared by at least two faces) has a well-defined inside
even where it is no manifold (edges shared by four faces, components that touch or overlap),
which exact booleans refuse. Its winding number at a point is the signed solid angle it
subtends there over 4π: 1 inside an outward-facing surface, 0 outside, 2 where two closed
components overlap (Jacobson et al., "Robust inside-outside segmentation using generalized
winding numbers", SIGGRAPH 2013).
"""

from __future__ import annotations

import numpy as np
import trimesh
from trimesh.grouping import group_rows

#: Point-face pairs per block (a dozen (points, faces) float64 arrays live at once).
_BLOCK_ENTRIES = 1_000_000


def boundary_edges(mesh: trimesh.Trimesh) -> np.ndarray:
    """(K, 2) vertex indices (sorted per edge) of the edges of ``mesh`` used by one face only."""
    edges = mesh.edges_sorted
    return edges[group_rows(edges, require_count=1)] if len(edges) else edges


def is_closed(mesh: trimesh.Trimesh) -> bool:
    """True when no edge of ``mesh`` bounds a single face (watertight meshes included)."""
    return len(mesh.faces) > 0 and len(boundary_edges(mesh)) == 0


def winding_numbers(triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Winding number (N,) of the surface ``triangles`` (F, 3, 3) at ``points`` (N, 3), by
    the solid angle of each triangle (van Oosterom & Strackee, 1983).

    With ``a = A - p`` etc. for the corners ``A, B, C``, every term is a product with ``p``
    plus a per-face constant (``det(a, b, c) = det(A, B, C) - p·(A×B + B×C + C×A)``,
    ``a·b = A·B - p·(A + B) + p·p``), so a block of points costs a few matrix products.
    """
    tri = np.asarray(triangles, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    corners = [tri[:, k] for k in range(3)]  # A, B, C: (F, 3) each
    A, B, C = corners
    det_abc = np.einsum("fi,fi->f", A, np.cross(B, C))
    normal_sum = np.cross(A, B) + np.cross(B, C) + np.cross(C, A)
    pairs = [(A, B), (B, C), (C, A)]
    pair_dots = [np.einsum("fi,fi->f", u, v) for u, v in pairs]
    pair_sums = [u + v for u, v in pairs]
    squares = [np.einsum("fi,fi->f", u, u) for u in corners]
    out = np.empty(len(points))
    block = max(1, _BLOCK_ENTRIES // max(1, len(tri)))
    for start in range(0, len(points), block):
        p = points[start : start + block]
        pp = np.einsum("ni,ni->n", p, p)[:, None]
        la, lb, lc = (np.sqrt(np.maximum(sq - 2 * p @ u.T + pp, 0.0)) for sq, u in zip(squares, corners))
        ab, bc, ca = (d - p @ s.T + pp for d, s in zip(pair_dots, pair_sums))
        triple = det_abc - p @ normal_sum.T
        dots = la * lb * lc + ab * lc + bc * la + ca * lb
        out[start : start + block] = np.arctan2(triple, dots).sum(axis=1) / (2 * np.pi)
    return out


def inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(N,) bool: ``points`` (N, 3) inside the closed ``mesh`` (winding number above one half
    in magnitude, whichever way the surface faces). Points outside its bounding box are
    outside without a sum."""
    points = np.asarray(points, dtype=np.float64)
    lo, hi = mesh.bounds
    boxed = np.all((points >= lo) & (points <= hi), axis=1)
    result = np.zeros(len(points), dtype=bool)
    if boxed.any():
        result[boxed] = np.abs(winding_numbers(mesh.triangles, points[boxed])) > 0.5
    return result
