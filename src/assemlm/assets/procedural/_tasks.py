"""Shared helpers of the four real-task sets (DESIGN 9): ``task_insert_plug``,
``task_store_cans``, ``task_insert_flower`` and ``task_build_blocks``.

These are the paper's fixed real objects. Every set keeps the sizes the paper states exactly
(module constants of the set) and holds the sizes it does not state in a frozen dataclass of
lengths. ``build(None)`` builds the paper's object from the dataclass defaults; ``build(rng)``
(a procedural instance) scales each unstated length by its own factor drawn uniformly in
``[1 - JITTER, 1 + JITTER]``, so instances differ a little while every stated size stays exact.

Also here: the shapes the sets need beyond :mod:`.shapes`, a solid of revolution (exact
vertices, built with trimesh) and a round tube swept along a planar curve (manifold3d). Lengths
are in metres, z up; angles in radians unless a name says degrees.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
import trimesh
from manifold3d import CrossSection, Manifold, OpType

#: Largest relative change of an unstated size in a seeded instance (±5%).
JITTER = 0.05

Dims = TypeVar("Dims")
#: Centreline of a planar tube: arc length s (m, shape (n,)) -> (points (n, 3) in metres,
#: tangent angle from +z towards +x (n,) in radians). The curve lies in the xz plane.
Centreline = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


# ----------------------------------------------------------------------------- variation
def jittered(dims: Dims, rng: np.random.Generator | None) -> Dims:
    """``dims`` (a dataclass of unstated lengths) with every field scaled by its own factor in
    ``[1 - JITTER, 1 + JITTER]`` drawn from ``rng`` in field order; ``dims`` itself for
    ``rng is None`` (the paper's object)."""
    if rng is None:
        return dims
    fields = dataclasses.fields(dims)
    factors = rng.uniform(1.0 - JITTER, 1.0 + JITTER, size=len(fields))
    return dataclasses.replace(
        dims, **{f.name: float(getattr(dims, f.name)) * float(k) for f, k in zip(fields, factors)}
    )


# ----------------------------------------------------------------------------- shapes
def revolved(profile_rz: Sequence[Sequence[float]], segments: int) -> trimesh.Trimesh:
    """Closed solid of revolution about the z axis.

    ``profile_rz`` is the outline of one half cross-section as (radius, z) points in metres,
    counter-clockwise in the (r, z) plane, starting and ending on the axis (r = 0). Each ring
    has ``segments`` vertices (a multiple of 4 puts vertices on the +-x and +-y axes, so a ring
    of radius r spans exactly 2 r in x and in y). Vertices are exact (no float32 rounding, unlike
    manifold3d's cross-sections).
    """
    profile = np.asarray(profile_rz, dtype=np.float64)
    if profile[0, 0] != 0.0 or profile[-1, 0] != 0.0:
        raise ValueError("the profile must start and end on the axis (r = 0)")
    mesh = trimesh.creation.revolve(profile, sections=segments)
    if not mesh.is_volume:
        raise ValueError("the revolved profile is not a closed, outward-facing solid")
    return mesh


def planar_tube(centreline: Centreline, length: float, radius: float, segments: int = 16, slices: int = 80) -> Manifold:
    """Round tube of ``radius`` along a planar ``centreline`` of arc ``length`` (metres).

    A straight cylinder along z (``slices`` sections) is bent so that its axis point at height s
    goes to the centreline point at arc length s and each section stays perpendicular to the
    curve (normal (cos a, 0, -sin a), binormal +y for tangent angle a). The start cap lies in
    the plane through the curve's start perpendicular to its tangent. The curve's radius of
    curvature must exceed ``radius``.
    """
    circle = CrossSection.circle(radius, segments)
    straight = Manifold.extrude(circle, length, n_divisions=slices)

    def bend(points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        centre, angle = centreline(np.clip(points[:, 2], 0.0, length))
        normal = np.stack([np.cos(angle), np.zeros_like(angle), -np.sin(angle)], axis=1)
        return centre + points[:, :1] * normal + points[:, 1:2] * np.array([0.0, 1.0, 0.0])

    return straight.warp_batch(bend)


def ellipsoid(radii: Sequence[float], segments: int = 24) -> Manifold:
    """Ellipsoid centred at the origin with semi-axes ``radii`` (3,) along x, y, z (metres)."""
    return Manifold.sphere(1.0, segments).scale(tuple(float(r) for r in radii))


def union(solids: Sequence[Manifold]) -> Manifold:
    """The boolean union of ``solids`` (one watertight solid where they touch or overlap)."""
    return Manifold.batch_boolean(list(solids), OpType.Add)


def build_order(names: list[str]) -> list[int]:
    """The explicit assembly order "parts in the order ``build`` returns them" (0..n-1)."""
    return list(range(len(names)))
