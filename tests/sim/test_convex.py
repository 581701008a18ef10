"""Convex decompositions: a convex part is its hull, a concave one becomes pieces, and the
cache is keyed by content (reused when unchanged, never stale when the mesh changes)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from assemlm.config import DecompositionConfig
from assemlm.sim.convex import ConvexCache, mesh_key, read_obj_hulls


def l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box((1.0, 0.2, 0.2), trimesh.transformations.translation_matrix((0.5, 0.1, 0.1)))
    b = trimesh.creation.box((0.2, 1.0, 0.2), trimesh.transformations.translation_matrix((0.1, 0.7, 0.1)))
    return trimesh.boolean.union([a, b])


def test_convex_part_is_one_hull(tmp_path):
    cache = ConvexCache(tmp_path, DecompositionConfig())
    got = cache.get(trimesh.creation.box((0.3, 0.2, 0.1)))
    assert len(got.hulls) == 1 and got.volume == pytest.approx(0.006)
    np.testing.assert_allclose(got.centroid, 0.0, atol=1e-12)


@pytest.mark.parametrize("method", ["vhacd", "coacd"])
def test_concave_part_becomes_pieces(tmp_path, method):
    mesh = l_shape()
    got = ConvexCache(tmp_path, DecompositionConfig(method=method, max_hulls=8)).get(mesh)
    assert len(got.hulls) >= 2
    assert got.volume == pytest.approx(mesh.volume, rel=0.35)
    hull_volume = mesh.convex_hull.volume
    assert got.volume < 0.8 * hull_volume  # the notch stays empty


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
    assert all(np.array_equal(a, b) for a, b in zip(read_obj_hulls(got.path), got.hulls))


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="'coacd' or 'vhacd'"):  # pydantic names the choices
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
