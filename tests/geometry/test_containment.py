"""Generalised winding numbers: exact values on hand-built surfaces, closed non-manifolds."""

from __future__ import annotations

import numpy as np
import trimesh

from assemlm.geometry.containment import inside, is_closed, winding_numbers


def cube(centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    mesh.apply_translation(centre)
    return mesh


def edge_sharing_cubes() -> trimesh.Trimesh:
    """Two unit cubes meeting along one edge: closed, but that edge bounds four faces."""
    mesh = trimesh.util.concatenate([cube((0.5, 0.5, 0.5)), cube((-0.5, -0.5, 0.5))])
    mesh.merge_vertices()
    return mesh


def test_one_octant_triangle_subtends_an_eighth_of_the_sphere() -> None:
    octant = np.eye(3)[None]  # the triangle (e1, e2, e3) seen from the origin: 4π/8
    assert np.isclose(winding_numbers(octant, np.zeros((1, 3)))[0], 1 / 8, atol=1e-12)


def test_cube_inside_is_one_outside_zero_and_inward_faces_minus_one() -> None:
    points = np.array([[0.0, 0.0, 0.0], [0.4, -0.3, 0.2], [0.6, 0.0, 0.0], [3.0, 2.0, 1.0]])
    np.testing.assert_allclose(winding_numbers(cube().triangles, points), [1, 1, 0, 0], atol=1e-12)
    flipped = cube()
    flipped.invert()
    np.testing.assert_allclose(winding_numbers(flipped.triangles, points), [-1, -1, 0, 0], atol=1e-12)
    np.testing.assert_array_equal(inside(flipped, points), [True, True, False, False])


def test_overlapping_components_count_twice() -> None:
    both = trimesh.util.concatenate([cube(), cube((0.5, 0.0, 0.0))])
    w = winding_numbers(both.triangles, np.array([[0.25, 0.0, 0.0], [-0.4, 0.0, 0.0], [0.9, 0.0, 0.0]]))
    np.testing.assert_allclose(w, [2, 1, 1], atol=1e-12)


def test_a_closed_non_manifold_has_an_inside() -> None:
    mesh = edge_sharing_cubes()
    assert is_closed(mesh) and not mesh.is_watertight
    points = np.array([[0.5, 0.5, 0.5], [-0.5, -0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.5]])
    np.testing.assert_array_equal(inside(mesh, points), [True, True, False, False])


def test_an_open_box_is_not_closed() -> None:
    mesh = cube()
    mesh.update_faces(np.arange(len(mesh.faces)) > 1)  # one side removed
    assert not is_closed(mesh)
    assert is_closed(cube())
