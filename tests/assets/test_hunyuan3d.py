"""Mesh cleaning and the ``hunyuan3d`` adapter: floaters, holes, decimation, sizes, poses, errors."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import trimesh

import assemlm.assets.cleaning as cleaning
from assemlm.assets.adapters import ADAPTERS, AdapterError
from assemlm.assets.ingest import ingest
from assemlm.assets.store import read_object
from assemlm.config import PROJECT_ROOT, load_params
from tests.assets.fixtures_hunyuan3d import build, punch_hole, subdivided_box, tasks, write_task

ADAPTER = ADAPTERS["hunyuan3d"]
CM = 0.01


def spheres(centres, radius=0.1) -> list[trimesh.Trimesh]:
    return [trimesh.creation.icosphere(subdivisions=1, radius=radius).apply_translation(c) for c in centres]


# ----------------------------------------------------------------------------- cleaning
def test_remove_floaters_drops_exactly_the_small_bodies():
    body = subdivided_box((2, 2, 2))
    floaters = spheres([(3, 0, 0), (0, 3, 0), (0, 0, 3)])
    mesh = trimesh.util.concatenate([body, *floaters])
    cleaned, changes = cleaning.remove_floaters(mesh, 0.01)
    share = sum(f.area for f in floaters) / mesh.area
    assert changes == [f"removed 3 floating fragments ({100 * share:.2g}% of area)"]
    assert len(cleaned.faces) == len(body.faces)
    np.testing.assert_array_equal(cleaned.bounds, body.bounds)
    assert cleaned.is_watertight and mesh.vertices.shape == (len(body.vertices) + 3 * 42, 3)  # input untouched


def test_remove_floaters_keeps_bodies_above_the_share():
    big, second = subdivided_box((2, 2, 2)), subdivided_box((1, 1, 1)).apply_translation((3, 0, 0))
    mesh = trimesh.util.concatenate([big, second, *spheres([(0, 3, 0)], 0.05)])
    cleaned, changes = cleaning.remove_floaters(mesh, 0.05)
    assert len(cleaned.faces) == len(big.faces) + len(second.faces)
    assert changes[0].startswith("removed 1 floating fragment (") and changes[1] == (
        "kept 2 separate bodies, each at least 5% of the area"
    )
    assert cleaning.remove_floaters(big, 0.05)[1] == []


def test_bodies_need_merged_vertices():
    body = subdivided_box((2, 2, 2), times=1)
    split = body.vertices[body.faces.reshape(-1)]
    seams = trimesh.Trimesh(split, np.arange(len(split)).reshape(-1, 3), process=False)
    assert len(seams.split(only_watertight=False)) == len(body.faces)  # every face alone
    merged, changes = cleaning.merge_duplicate_vertices(seams)
    assert changes == [f"merged {len(split) - len(body.vertices)} duplicate vertices"]
    assert merged.is_watertight and len(merged.split(only_watertight=False)) == 1


def test_fill_holes_closes_a_punched_face_exactly():
    box = subdivided_box((2, 2, 2))
    holed, removed = punch_hole(box, (0, 0, 1))
    assert removed == 6 and cleaning.hole_count(holed) == 1 and not holed.is_watertight
    filled, changes = cleaning.fill_holes(holed)
    assert changes == ["filled 1 hole: watertight"]
    assert filled.is_watertight and len(filled.faces) == len(box.faces) - 6 + 4
    assert filled.area == pytest.approx(box.area, rel=1e-12) and filled.volume == pytest.approx(8.0, rel=1e-12)
    assert cleaning.fill_holes(box)[1] == []


def test_fill_holes_counts_every_hole():
    tube = trimesh.creation.cylinder(radius=1, height=2, sections=12)
    ends = np.abs(tube.triangles_center[:, 2]) > 0.999  # the two caps
    open_tube = trimesh.Trimesh(tube.vertices, tube.faces[~ends], process=False)
    open_tube.remove_unreferenced_vertices()
    assert cleaning.hole_count(open_tube) == 2
    filled, changes = cleaning.fill_holes(open_tube)
    assert changes == ["filled 2 holes: watertight"] and filled.volume == pytest.approx(tube.volume, rel=1e-9)


def test_decimation_falls_back_to_vertex_clustering(monkeypatch):
    monkeypatch.setattr(cleaning, "quadric_decimation_available", lambda: False)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    out, changes = cleaning.decimate(sphere, 500)
    assert 250 < len(out.faces) <= 500
    assert changes[0].startswith(f"decimated {len(sphere.faces)} -> {len(out.faces)} faces (vertex clustering on a ")
    assert "fast_simplification is not installed" in changes[0]
    _, cell = cleaning.decimate_by_clustering(sphere, 500)
    radius = np.linalg.norm(out.vertices, axis=1)  # cluster means stay near the surface
    assert np.all(np.abs(radius - 1) < cell * np.sqrt(3))
    assert cleaning.decimate(sphere, len(sphere.faces))[1] == []


def test_decimation_uses_quadric_when_installed():
    if not cleaning.quadric_decimation_available():
        pytest.skip("fast_simplification is not installed: decimation uses vertex clustering")
    out, changes = cleaning.decimate(trimesh.creation.icosphere(subdivisions=4), 500)
    assert len(out.faces) <= 500 and "quadric decimation (fast_simplification)" in changes[0]


def test_clean_mesh_runs_the_steps_in_order():
    body, _ = punch_hole(subdivided_box((2, 2, 2)), (0, 0, 1))
    mesh = trimesh.util.concatenate([body, *spheres([(3, 0, 0)])])
    cleaned, changes = cleaning.clean_mesh(mesh, 0.01, True, None)
    assert changes[0] == "dropped 1 unused vertex"  # the punched vertex
    assert [c.split(" ")[0] for c in changes[1:]] == ["removed", "filled"] and cleaned.is_watertight
    assert cleaning.clean_mesh(mesh, 0.01, False, None)[1][-1].startswith("removed")


# ----------------------------------------------------------------------------- adapter
@pytest.fixture
def objects(tmp_path: Path) -> dict:
    build(tmp_path)
    opts = ADAPTER.options({})
    return {r.object_id: ADAPTER.load(r, opts) for r in ADAPTER.discover(tmp_path, opts, 0)}


def part(obj, name: str) -> trimesh.Trimesh:
    return dict(obj.parts)[name]


def test_cleaning_removes_exactly_the_floaters_and_fills_the_holes(objects):
    for task in tasks():
        obj = objects[task.name]
        for fixture in task.parts:
            mesh = part(obj, fixture.name)
            notes = [c.split(": ", 1)[1] for c in obj.changes if c.startswith(f"part {fixture.name!r}: ")]
            n = len(fixture.floaters)
            assert notes[1].startswith(f"removed {n} floating fragment{'s' if n > 1 else ''} (")
            hole = fixture.hole_at is not None
            assert ("filled 1 hole: watertight" in notes) == hole
            assert len(mesh.faces) == len(fixture.body.faces) - (6 - 4) * hole  # 6 faces out, a 4-face fan in
            assert mesh.is_watertight
            assert notes[0].startswith("merged ") and "turned from glTF y-up to z-up" in notes


def test_sizes_equal_the_manifest(objects):
    blocks, board = objects["blocks"], objects["peg_board"]
    for obj, name, extents_cm in (
        (blocks, "base", (6, 4, 2)),
        (blocks, "top", (2, 3, 1.5)),  # top turned 90 deg
        (board, "plate", (5, 5, 1)),
    ):
        np.testing.assert_allclose(part(obj, name).extents, np.array(extents_cm) * CM, rtol=1e-6, atol=0)
    peg = part(board, "peg").copy()
    peg.apply_translation(-peg.bounds.mean(axis=0))
    half = np.radians(15)
    peg.apply_transform(trimesh.transformations.quaternion_matrix([np.cos(half), 0, 0, -np.sin(half)]))
    np.testing.assert_allclose(peg.extents, np.array([1, 1, 3]) * CM, rtol=1e-6, atol=0)  # longest side 3 cm
    assert any(c.startswith("part 'top': scaled to 3 x 2 x 1.5 cm (") for c in blocks.changes)
    assert any("part 'peg': scaled to 1 x 1 x 3 cm (" in c and "m per GLB unit)" in c for c in board.changes)


def test_parts_touch_where_the_manifest_puts_them(objects):
    blocks, board = objects["blocks"], objects["peg_board"]
    base, top = part(blocks, "base").bounds, part(blocks, "top").bounds
    assert top[0, 2] == pytest.approx(base[1, 2], abs=1e-12) == pytest.approx(0.02, abs=1e-12)
    np.testing.assert_allclose(top.mean(axis=0), [0.005, 0, 0.0275], atol=1e-12)
    assert np.all(top[0, :2] >= base[0, :2]) and np.all(top[1, :2] <= base[1, :2])
    plate, peg = part(board, "plate").bounds, part(board, "peg").bounds
    assert peg[0, 2] == pytest.approx(plate[1, 2], abs=1e-12) == pytest.approx(0.01, abs=1e-12)
    np.testing.assert_allclose(peg.mean(axis=0), [0.01, 0.01, 0.025], atol=1e-12)
    for obj in objects.values():
        assert (obj.up, obj.metres_per_unit) == ("z", 1.0)
    assert board.order == [0, 1] and blocks.order is None
    assert (blocks.license, board.license) == ("CC0-1.0", "unspecified")


def test_ingest_accepts_and_reports_every_change(tmp_path: Path):
    build(tmp_path / "raw")
    report = ingest_tasks(tmp_path / "raw", tmp_path / "store")
    assert [a.id for a in report.accepted] == ["blocks", "peg_board"] and report.rejected == []
    repairs = [(r.object_id, r.repair) for r in report.repairs]
    for expected in [
        ("blocks", "part 'base': removed 3 floating fragments (0.76% of area)"),
        ("blocks", "part 'base': filled 1 hole: watertight"),
        ("blocks", "part 'top': removed 1 floating fragment (0.28% of area)"),
        ("peg_board", "part 'peg': removed 2 floating fragments (0.53% of area)"),
    ]:
        assert expected in repairs
    assert any(o == "blocks" and r.startswith("part 'base': scaled to 6 x 4 x 2 cm") for o, r in repairs)
    record, _ = read_object(tmp_path / "store" / "hunyuan3d" / "blocks")
    assert record.scale_m == pytest.approx(0.06, rel=1e-9) and record.original_up == "z"
    assert record.category == "blocks" and [p.name for p in record.parts] == ["base", "top"]


def test_decimation_option(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(cleaning, "quadric_decimation_available", lambda: False)
    build(tmp_path)
    opts = ADAPTER.options({"max_faces": 100})
    obj = ADAPTER.load(ADAPTER.discover(tmp_path, opts, 0)[0], opts)
    assert all(len(m.faces) <= 100 for m in obj.meshes)
    assert any(c.startswith("part 'base': decimated 190 -> ") for c in obj.changes)


def ingest_tasks(root: Path, out: Path, options: dict | None = None):
    params = load_params(
        PROJECT_ROOT / "params.yaml",
        overrides={
            "assets.procedural.categories": [],
            "assets.sources": [{"adapter": "hunyuan3d", "path": str(root), "options": options or {}}],
        },
    )
    return ingest(params, out, progress=False, workdir=root.parent)


# ----------------------------------------------------------------------------- broken inputs
def broken(tmp_path: Path, edit) -> tuple[Path, object]:
    task = tasks()[0]
    manifest = copy.deepcopy(task.manifest)
    edit(manifest)
    path = write_task(tmp_path, task, manifest)
    return path, ADAPTER.discover(tmp_path, ADAPTER.options({}), 0)[0]


@pytest.mark.parametrize(
    "edit, key, message",
    [
        (lambda m: m["parts"][0].update(colour="red"), "parts.0.colour", "unknown key"),
        (lambda m: m.update(units="cm"), "units", "unknown key"),
        (lambda m: m["parts"][0].update(size_cm=[-6.0, 4.0, 2.0]), "parts.0.size_cm", "positive number"),
        (lambda m: m["parts"][0].update(size_cm=[6.0, 4.0]), "parts.0.size_cm", "three positive numbers"),
        (lambda m: m["parts"][1].update(size_cm=-3), "parts.1.size_cm", "positive number"),
        (lambda m: m["parts"][1].update(size_cm="3 cm"), "parts.1.size_cm", "positive number"),
        (lambda m: m["parts"][1]["pose"].update(quaternion_wxyz=[1, 0, 0, 0]), "parts.1.pose", "not both"),
        (lambda m: m["parts"][0]["pose"].update(quaternion_wxyz=[2, 0, 0, 0]), "parts.0.pose", "norm 2"),
        (lambda m: m["parts"][0].pop("pose"), "parts.0.pose", "Field required"),
        (lambda m: m.update(macro_category="toys"), "macro_category", "daily"),
        (lambda m: m.update(order=[0, 0]), "<root>", "permutation"),
    ],
)
def test_broken_manifest_names_file_and_key(tmp_path: Path, edit, key, message):
    path, ref = broken(tmp_path, edit)
    with pytest.raises(AdapterError) as err:
        ADAPTER.load(ref, ADAPTER.options({}))
    text = str(err.value)
    assert text.startswith(f"{path}: invalid manifest")
    assert any(line.strip().startswith(f"{key}") and message in line for line in text.splitlines()), text


def test_missing_glb_names_file_and_key(tmp_path: Path):
    path, ref = broken(tmp_path, lambda m: m["parts"][1].update(file="lost.glb"))
    with pytest.raises(AdapterError, match=rf"^{path}: parts.1.file: no such file {path.parent / 'lost.glb'}$"):
        ADAPTER.load(ref, ADAPTER.options({}))


def test_sizes_that_do_not_fit_the_reconstruction_are_an_error(tmp_path: Path):
    path, ref = broken(tmp_path, lambda m: m["parts"][0].update(size_cm=[2.0, 4.0, 6.0]))  # axes swapped
    message = rf"^{path}: parts.0.size_cm: \[2.0, 4.0, 6.0\] cm changes the reconstruction's aspect ratio by 800.0%"
    with pytest.raises(AdapterError, match=message):
        ADAPTER.load(ref, ADAPTER.options({}))


def test_a_broken_task_is_a_rejection_the_others_go_on(tmp_path: Path):
    build(tmp_path / "raw")
    path = tmp_path / "raw" / "peg_board" / "manifest.yaml"
    path.write_text(path.read_text().replace("size_cm: 3.0", "size_cm: -3.0"))
    report = ingest_tasks(tmp_path / "raw", tmp_path / "store")
    assert [a.id for a in report.accepted] == ["blocks"]
    (rejection,) = report.rejected
    assert rejection.file == str(path) and rejection.category == "peg_board"
    assert "parts.1.size_cm" in rejection.reason


def test_discover_needs_task_folders(tmp_path: Path):
    with pytest.raises(AdapterError, match="no <task>/manifest.yaml found"):
        ADAPTER.discover(tmp_path, ADAPTER.options({}), 0)
    with pytest.raises(AdapterError, match="no such folder"):
        ADAPTER.discover(tmp_path / "absent", ADAPTER.options({}), 0)
    with pytest.raises(ValueError, match="extra"):
        ADAPTER.options({"floaters": 0.1})
