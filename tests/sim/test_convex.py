"""Convex decompositions: a convex part is its hull, a concave one becomes pieces, and the
cache is keyed by content (reused when unchanged, never stale when the mesh changes)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from assemlm.config import DecompositionConfig
from assemlm.sim.convex import (
    ConvexCache,
    decomposer,
    hull_mass_properties,
    mesh_key,
    read_obj,
    vtk_faces,
)


def l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box((1.0, 0.2, 0.2), trimesh.transformations.translation_matrix((0.5, 0.1, 0.1)))
    b = trimesh.creation.box((0.2, 1.0, 0.2), trimesh.transformations.translation_matrix((0.1, 0.7, 0.1)))
    return trimesh.boolean.union([a, b])


def test_convex_part_is_one_hull(tmp_path):
    cache = ConvexCache(tmp_path, DecompositionConfig())
    got = cache.get(trimesh.creation.box((0.3, 0.2, 0.1)))
    assert len(got.hulls) == 1 and got.volume == pytest.approx(0.006)
    np.testing.assert_allclose(got.centroid, 0.0, atol=1e-12)


def covered(hulls, points: np.ndarray) -> np.ndarray:
    """(N,) bool: the point lies in one of the hulls."""
    inside = np.zeros(len(points), dtype=bool)
    for vertices in hulls:
        inside |= Delaunay(vertices).find_simplex(points) >= 0
    return inside


@pytest.mark.parametrize("method", ["vhacd", "coacd"])
def test_concave_part_becomes_pieces_that_fill_it_and_leave_the_notch_empty(tmp_path, method):
    mesh = l_shape()
    got = ConvexCache(tmp_path, DecompositionConfig(method=method, max_hulls=8)).get(mesh)
    assert len(got.hulls) >= 2
    assert got.volume == pytest.approx(mesh.volume, rel=0.05)
    points = np.random.default_rng(0).uniform((0.0, 0.0, 0.0), (1.0, 1.2, 0.2), (4000, 3))
    in_part = ((points[:, 0] <= 1.0) & (points[:, 1] <= 0.2)) | ((points[:, 0] <= 0.2) & (points[:, 1] <= 1.2))
    inside = covered(got.hulls, points)
    assert inside[in_part].mean() > 0.97  # pieces of the volume, not slivers of the surface
    assert inside[~in_part].mean() < 0.05  # the notch stays empty


def test_cache_is_reused_and_keyed_by_content(tmp_path):
    cache = ConvexCache(tmp_path, DecompositionConfig())
    mesh = l_shape()
    first = cache.get(mesh)
    assert not first.cached and first.path.is_file()
    again = cache.get(mesh)
    assert again.cached and again.seconds == 0.0 and again.path == first.path
    assert all(np.array_equal(a, b) for a, b in zip(first.hulls, again.hulls))
    moved = mesh.copy()
    moved.apply_translation((0.0, 0.0, 0.5))
    assert not cache.get(moved).cached
    assert mesh_key(mesh, DecompositionConfig()) != mesh_key(mesh, DecompositionConfig(max_hulls=4))
    assert len(list(tmp_path.rglob("*.obj"))) == 2


def test_obj_round_trip(tmp_path):
    got = ConvexCache(tmp_path, DecompositionConfig()).get(l_shape())
    assert all(np.array_equal(a, b) for a, b in zip(read_obj(got.path)[0], got.hulls))
    for vertices, faces in zip(*read_obj(got.path)):  # each hull's own triangles, indexed from 0
        hull = trimesh.Trimesh(vertices, faces, process=False)
        assert faces.min() == 0 and faces.max() == len(vertices) - 1 and hull.is_watertight


def test_hull_mass_properties_by_hand():
    """A right tetrahedron of legs 1, 2, 3: volume 1 and centroid (1/4, 2/4, 3/4), whatever
    the triangles' winding; a flat hull has none."""
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]])
    outward = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    for faces in (outward, outward[:, ::-1], np.array([outward[0], outward[1][::-1], *outward[2:]])):
        volume, centroid = hull_mass_properties(vertices, faces)
        assert volume == pytest.approx(1.0, rel=1e-12)
        np.testing.assert_allclose(centroid, [0.25, 0.5, 0.75], atol=1e-12)
    box = trimesh.creation.box((0.3, 0.2, 0.1), trimesh.transformations.translation_matrix((1.0, 2.0, 3.0)))
    volume, centroid = hull_mass_properties(box.vertices, box.faces)
    assert volume == pytest.approx(0.006, rel=1e-12)
    np.testing.assert_allclose(centroid, [1.0, 2.0, 3.0], atol=1e-12)
    assert hull_mass_properties(vertices[:3], np.array([[0, 1, 2], [0, 2, 1]])) == (0.0, pytest.approx(np.zeros(3)))


def test_a_cache_rereads_nothing_it_has_read(tmp_path):
    cache = ConvexCache(tmp_path, DecompositionConfig())
    mesh = l_shape()
    first = cache.get(mesh)
    first.path.write_text("not an OBJ")  # a second read of the file would fail
    again = cache.get(mesh)
    assert again.cached and again.seconds == 0.0 and again.volume == first.volume
    assert all(np.array_equal(a, b) for a, b in zip(first.hulls, again.hulls))


def test_auto_takes_coacd_for_small_parts_and_vhacd_for_large_ones():
    auto = DecompositionConfig(method="auto", coacd_max_faces=100)
    assert [decomposer(n, auto) for n in (12, 100, 101)] == ["coacd", "coacd", "vhacd"]
    assert decomposer(12, DecompositionConfig(method="vhacd")) == "vhacd"


def test_vtk_faces_is_the_flat_polygon_layout():
    assert vtk_faces(np.array([[0, 1, 2], [2, 1, 3]])).tolist() == [3, 0, 1, 2, 3, 2, 1, 3]


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="'auto', 'coacd' or 'vhacd'"):  # pydantic names the choices
        DecompositionConfig(method="qhull")


def test_open_surface_is_its_hull_and_a_flat_part_has_a_centre(tmp_path):
    cache = ConvexCache(tmp_path, DecompositionConfig())
    open_box = trimesh.creation.box((0.4, 0.2, 0.2))
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)  # one side left open
    got = cache.get(open_box)
    assert len(got.hulls) == 1 and got.volume == pytest.approx(0.016)
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    got = cache.get(flat)
    assert got.volume == 0.0
    np.testing.assert_allclose(got.centroid, [0.5, 0.5, 0.0])


def test_a_damaged_cache_file_is_named(tmp_path):
    path = tmp_path / "bad.obj"
    path.write_text("o hull_0\nv 0 0 0\nv 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match=r"bad\.obj: hull 0 is not three numbers"):
        read_obj(path)
