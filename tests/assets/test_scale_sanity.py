"""Scale sanity: parts that are no solid, objects of implausible real size, parts of mixed
scales (named before the zero-area check, which the smaller part would fail once normalized),
and part mesh files too large to read. Sizes are longest bounding-box sides. The broken
objects of ``tests/bad_inputs/scale_and_bombs.py`` are ingested in ``tests/test_bad_inputs.py``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from assemlm.assets import meshio
from assemlm.assets.ingest import canonicalize
from assemlm.assets.meshio import MeshReadError, load_mesh
from assemlm.assets.validate import (
    MAX_PART_RATIO,
    SIZE_RANGE_M,
    check_parts,
    mixed_scale_problems,
    size_problems,
    solid_problem,
    validate_object,
)
from tests.assets.fixtures_folder import ingest_source, tower, write_mesh, write_parts

TAU = 0.06


def triangles(n: int) -> trimesh.Trimesh:
    """``n`` triangles of a tetrahedron (not flat; open for n < 4)."""
    tet = trimesh.creation.box().vertices[[0, 3, 5, 6]]
    faces = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])[:n]
    return trimesh.Trimesh(tet, faces, process=False)


# ----------------------------------------------------------------------------- solids
def test_fewer_than_four_triangles_or_flat_is_no_solid():
    assert solid_problem(triangles(1)) == "a single triangle, not a solid part"
    assert solid_problem(triangles(3)) == "only 3 triangles, not a solid part (a closed solid has at least 4)"
    assert solid_problem(triangles(4)) is None and triangles(4).is_watertight
    square = trimesh.Trimesh([[0, 0, 0.5], [1, 0, 0.5], [1, 1, 0.5], [0, 1, 0.5]], [[0, 1, 2], [0, 2, 3]])
    flat = square.subdivide()  # 8 triangles in z = 0.5
    assert len(flat.faces) == 8 and solid_problem(flat).startswith("flat (every vertex in one plane, no volume)")
    panel = trimesh.creation.box(extents=(1, 1, 2e-3))  # as thin as the thinnest real IKEA panel
    assert solid_problem(panel) is None


def test_single_triangle_part_is_rejected_naming_it():
    a = tower([(1.0, 1.0, 1.0)])[0]
    result = check_parts([a, triangles(1)], ["a", "b"])
    assert result.reasons == ["part 'b' (index 1): a single triangle, not a solid part"]


# ----------------------------------------------------------------------------- mixed scales
def test_mixed_scales_name_both_parts_in_metres_or_units():
    assert MAX_PART_RATIO == 1e4
    assert mixed_scale_problems({0: 1.0, 1: 1e4}, ["a", "b"]) == []  # the limit itself passes
    assert mixed_scale_problems({0: 2.0, 1: 0.5, 2: 2e4 + 1e-9}, ["a", "b", "c"]) == [
        "mixed scales: part 'c' (index 2) is 2e+04 units across, part 'b' (index 1) is 0.5 units across "
        "(ratio 4e+04; at most 10000 within one object)"
    ]
    assert mixed_scale_problems({0: 3.0, 1: 3e-5}, ["leg", "screw"], metres_per_unit=0.01) == [
        "mixed scales: part 'leg' (index 0) is 0.03 m across, part 'screw' (index 1) is 3e-07 m across "
        "(ratio 1e+05; at most 10000 within one object)"
    ]


def test_a_1m_part_beside_a_1e9m_part_is_mixed_scales_before_zero_area():
    a, b = tower([(1.0, 1.0, 1.0), (1e9, 1e9, 1e9)])
    raw = check_parts([a, b], ["a", "b"], metres_per_unit=1.0)
    assert raw.reasons == [
        "mixed scales: part 'b' (index 1) is 1e+09 m across, part 'a' (index 0) is 1 m across "
        "(ratio 1e+09; at most 10000 within one object)"
    ]
    # normalized, the 1 m part's area (6e-18 canonical units^2) is below MIN_AREA: mixed scales come first
    meshes, transform = canonicalize([a, b], "z")
    result = validate_object(meshes, ["a", "b"], TAU, scale_m=transform.scale_m(1.0))
    assert result.reasons[0].startswith("mixed scales: part 'b' (index 1) is 1e+09 m across, part 'a' (index 0) is")
    assert "part 'a' (index 0): zero surface area" in result.reasons[1:]


# ----------------------------------------------------------------------------- object size
def test_implausible_size_names_metres_and_bounds():
    assert SIZE_RANGE_M == (1e-3, 100.0)
    assert size_problems(None) == size_problems(1e-3) == size_problems(100.0) == []
    assert size_problems(1e9) == [
        "implausible size: the object is 1e+09 m across (plausible: 0.001 m to 100 m; a wrong unit?)"
    ]
    assert size_problems(9.9e-4) == [
        "implausible size: the object is 0.00099 m across (plausible: 0.001 m to 100 m; a wrong unit?)"
    ]
    meshes, _ = canonicalize(tower([(1.0, 1.0, 1.0), (1.0, 1.0, 1.0)]), "z")
    assert validate_object(meshes, ["a", "b"], TAU, scale_m=2e9).reasons == size_problems(2e9)
    assert validate_object(meshes, ["a", "b"], TAU, scale_m=2.0).ok


@pytest.mark.parametrize(("units", "accepted"), [("cm", True), ("mm", False)])
def test_object_size_is_canonical_extent_times_unit(tmp_path: Path, units: str, accepted: bool):
    # 0.2 x 0.2 x 0.1 under 0.1 x 0.1 x 0.3: longest side 0.4 units; cm: 0.004 m, mm: 0.0004 m
    root = tmp_path / "src"
    write_parts(root / "tiny", ["a.obj", "b.obj"], tower([(0.2, 0.2, 0.1), (0.1, 0.1, 0.3)]))
    (root / "tiny" / "object.yaml").write_text(f"units: {units}\n")
    write_parts(root / "other", ["a.obj", "b.obj"], tower([(1.0, 1.0, 1.0), (1.0, 1.0, 1.0)]))  # never all rejected
    report, stored = ingest_source("folder", root, tmp_path / "out")
    if accepted:
        assert stored["tiny"][0].scale_m == pytest.approx(0.004, rel=1e-12)
    else:
        (row,) = report.rejected
        assert row.object_id == "tiny"
        assert (
            row.reason == "implausible size: the object is 0.0004 m across (plausible: 0.001 m to 100 m; a wrong unit?)"
        )


# ----------------------------------------------------------------------------- mesh file size
def test_mesh_file_over_the_size_limit_is_refused_unread(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    path = write_mesh(tmp_path / "a.obj", tower([(1.0, 1.0, 1.0)])[0])
    size = path.stat().st_size
    monkeypatch.setattr(meshio, "MAX_MESH_BYTES", size)
    assert len(load_mesh(path).faces) == 12  # at the limit: read
    monkeypatch.setattr(meshio, "MAX_MESH_BYTES", size - 1)
    with pytest.raises(MeshReadError) as err:
        load_mesh(path)
    assert str(err.value) == (
        f"{path}: {size} bytes, more than the limit of {size - 1} bytes for one part mesh "
        "(assemlm.assets.meshio.MAX_MESH_BYTES)"
    )
