"""Validation: each rejection names its problem; repairs are recorded and never move vertices."""

from __future__ import annotations

import numpy as np
import trimesh

from assemlm.assets.ingest import canonicalize
from assemlm.assets.validate import check_parts, validate_object

TAU = 0.06


def box(centre, extents=(0.2, 0.2, 0.2)) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    return mesh


def canonical(meshes: list[trimesh.Trimesh]) -> list[trimesh.Trimesh]:
    return canonicalize(meshes, "z")[0]


def test_touching_parts_pass() -> None:
    meshes = canonical([box((0, 0, 0.1)), box((0, 0, 0.3)), box((0.2, 0, 0.1))])
    result = validate_object(meshes, ["a", "b", "c"], TAU)
    assert result.ok and result.reasons == [] and result.repairs == []


def test_far_part_is_disconnected() -> None:
    meshes = canonical([box((0, 0, 0.1)), box((0, 0, 0.3)), box((3, 0, 0.1))])
    result = validate_object(meshes, ["base", "top", "stray"], TAU)
    assert not result.ok
    (reason,) = result.reasons
    assert "disconnected" in reason and "'stray' (index 2)" in reason and "'top'" not in reason


def test_single_part() -> None:
    result = validate_object(canonical([box((0, 0, 0.1))]), ["only"], TAU)
    assert not result.ok and "fewer than 2 parts (1)" in result.reasons[0]


def test_nan_vertices() -> None:
    bad = box((0, 0, 0.3))
    bad.vertices[3] = np.nan
    result = validate_object([box((0, 0, 0.1)), bad], ["a", "b"], TAU)
    assert result.reasons == ["part 'b' (index 1): non-finite vertex coordinates (NaN/inf) in 1 vertices"]


def test_empty_mesh() -> None:
    result = validate_object([box((0, 0, 0.1)), trimesh.Trimesh()], ["a", "ghost"], TAU)
    assert result.reasons == ["part 'ghost' (index 1): empty mesh (0 vertices, 0 faces)"]


def test_zero_area_part() -> None:
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], faces=[[0, 1, 2]], process=False)
    result = check_parts([box((0, 0, 0.1)), flat], ["a", "line"])
    assert "part 'line' (index 1): zero surface area" in result.reasons
    assert "part 'line' (index 1): removed 1 degenerate faces" in result.repairs


def test_not_canonical_frame() -> None:
    result = validate_object([box((0, 0, 0.1)), box((0, 0, 0.3))], ["a", "b"], TAU)
    assert result.reasons and all("canonical frame" in r for r in result.reasons)


def test_repairs_recorded_and_vertices_kept() -> None:
    a = box((0, 0, 0.1))
    vertices = np.vstack([a.vertices, a.vertices[:1]])  # a duplicate vertex ...
    faces = np.vstack([a.faces, a.faces[:1], [[0, 0, 1]]])  # ... a duplicate and a degenerate face
    messy = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    meshes = canonical([messy, box((0, 0, 0.3))])
    result = validate_object(meshes, ["messy", "clean"], TAU)
    assert result.ok, result.reasons
    assert result.repairs == [
        "part 'messy' (index 0): removed 1 degenerate faces",
        "part 'messy' (index 0): merged 1 duplicate vertices",
        "part 'messy' (index 0): removed 1 duplicate faces",
    ]
    fixed = result.meshes[0]
    assert len(fixed.faces) == 12 and fixed.is_watertight
    assert {tuple(v) for v in fixed.vertices} <= {tuple(v) for v in meshes[0].vertices}
    assert result.meshes[1] is not meshes[1]  # copies; inputs untouched
    assert np.array_equal(result.meshes[1].vertices, meshes[1].vertices)


def edge_sharing_boxes() -> trimesh.Trimesh:
    """Two boxes meeting along one edge, as one part: closed, no manifold (like the side
    frames of IKEA's KLUBBO, whose posts and brackets share edges)."""
    mesh = trimesh.util.concatenate([box((0.1, 0.1, 0.1)), box((-0.1, -0.1, 0.1))])
    mesh.merge_vertices()
    return mesh


def test_closed_parts_that_are_no_manifold_are_checked_for_overlap() -> None:
    frame = edge_sharing_boxes()
    assert not frame.is_watertight
    sunk = validate_object(canonical([frame, box((0.1, 0.1, 0.25))]), ["frame", "sunk"], TAU)
    assert sunk.reasons == [
        "interpenetration: part 'frame' (index 0) and part 'sunk' (index 1) overlap by 25.00% of "
        "the smaller volume (tolerance 1%)"
    ]
    resting = validate_object(canonical([frame, box((0.1, 0.1, 0.3))]), ["frame", "resting"], TAU)
    assert resting.ok, resting.reasons
