"""Solid primitives for generators, built with manifold3d (exact, watertight booleans) and
converted to trimesh. Lengths are in metres; z is up."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from manifold3d import Manifold

#: Segments of a circle; hole and peg use the same count and phase so a smaller peg stays
#: strictly inside the hole polygon.
CIRCLE_SEGMENTS = 48


def box(lo: Sequence[float], hi: Sequence[float]) -> Manifold:
    """Axis-aligned box with corners ``lo`` and ``hi`` (3,)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if not (hi > lo).all():
        raise ValueError(f"box needs hi > lo, got {lo} .. {hi}")
    return Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def z_cylinder(radius: float, height: float, base: Sequence[float], segments: int = CIRCLE_SEGMENTS) -> Manifold:
    """Cylinder along +z with its bottom face centred at ``base`` (3,)."""
    if radius <= 0 or height <= 0:
        raise ValueError(f"cylinder needs radius, height > 0, got {radius}, {height}")
    solid = Manifold.cylinder(height, radius, radius, circular_segments=segments)
    return solid.translate(tuple(float(v) for v in base))


def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    """A manifold solid as a trimesh (float64 vertices, no processing)."""
    if solid.is_empty():
        raise ValueError("empty solid")
    mesh = solid.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
