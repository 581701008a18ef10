"""Exact prisms of axis-layered solids: the union is the solid, holes stay empty."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay
from shapely.geometry import Point, box

from assemlm.assets.procedural.task_build_blocks import (
    HOLE_DIAMETER,
    PEG_DIAMETER,
    BlocksDims,
    build,
    peg_centres,
)
from assemlm.sim.prisms import convex_parts, layer_axis, layered_prisms


def covered(pieces, points: np.ndarray) -> np.ndarray:
    """(N,) bool: the point lies in one of the convex pieces."""
    inside = np.zeros(len(points), dtype=bool)
    for vertices in pieces:
        inside |= Delaunay(vertices).find_simplex(points) >= 0
    return inside


def bored_slab() -> trimesh.Trimesh:
    """A 1 x 1 x 0.2 slab with a through hole of radius 0.2 along z at its centre."""
    slab = trimesh.creation.box((1.0, 1.0, 0.2))
    return trimesh.boolean.difference([slab, trimesh.creation.cylinder(0.2, 0.5, sections=32)])


def test_a_bored_slab_is_cut_exactly_and_its_hole_stays_empty():
    mesh = bored_slab()
    assert layer_axis(mesh) == 2
    pieces = layered_prisms(mesh)
    assert pieces is not None
    assert all(np.all(np.isclose(np.abs(p[:, 2]), 0.1)) for p in pieces)  # prisms through the slab
    points = np.random.default_rng(0).uniform(-0.5, 0.5, (20000, 3)) * (1, 1, 0.2)
    r = np.hypot(points[:, 0], points[:, 1])
    inside = covered(pieces, points)
    polygon_radius = 0.2 * np.cos(np.pi / 32)  # the hole is a 32-gon: exact between these radii
    assert inside[r > 0.2 + 1e-9].all()
    assert not inside[r < polygon_radius - 1e-9].any()
    volume = sum(trimesh.convex.convex_hull(p).volume for p in pieces)
    assert volume == pytest.approx(mesh.volume, rel=1e-9)


def test_an_l_shape_is_two_or_three_boxes():
    a = trimesh.creation.box((1.0, 0.2, 0.2), trimesh.transformations.translation_matrix((0.5, 0.1, 0.1)))
    b = trimesh.creation.box((0.2, 1.0, 0.2), trimesh.transformations.translation_matrix((0.1, 0.7, 0.1)))
    pieces = layered_prisms(trimesh.boolean.union([a, b]))  # y 0..0.2 along x, then x 0..0.2 up to y 1.2
    assert pieces is not None and len(pieces) in (2, 3)
    assert sum(trimesh.convex.convex_hull(p).volume for p in pieces) == pytest.approx(0.08, rel=1e-6)


def test_a_tilted_part_is_not_layered():
    mesh = bored_slab()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.3, (1, 0, 0)))
    assert layer_axis(mesh) is None and layered_prisms(mesh) is None


def test_convex_parts_of_a_square_with_a_square_hole_are_convex_and_tile_it():
    polygon = box(0, 0, 3, 3).difference(box(1, 1, 2, 2))
    parts = convex_parts(polygon)
    assert 4 <= len(parts) <= 8
    assert all(p.convex_hull.area == pytest.approx(p.area) for p in parts)
    assert sum(p.area for p in parts) == pytest.approx(8.0)
    assert not any(p.contains(Point(1.5, 1.5)) for p in parts)


def test_the_build_blocks_seat_keeps_its_half_millimetre_clearance_around_each_peg():
    parts = dict(build(None))
    seat = parts["seat"]
    pieces = layered_prisms(seat)
    assert pieces is not None
    z = seat.bounds[0, 2] + 0.004  # inside the holes' depth
    rng = np.random.default_rng(0)
    for x, y in peg_centres(BlocksDims()):  # build(None): the unjittered chair
        angle = rng.uniform(0, 2 * np.pi, 200)
        for radius, expected in ((PEG_DIAMETER / 2, False), (HOLE_DIAMETER / 2 + 1e-5, True)):
            ring = np.column_stack((x + radius * np.cos(angle), y + radius * np.sin(angle), np.full(200, z)))
            assert (covered(pieces, ring) == expected).all()
