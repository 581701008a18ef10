"""Ingestion over several sources: optional sources, failing required ones, orientation repair."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from assemlm.assets.adapters import AdapterError
from assemlm.assets.ingest import ingest
from assemlm.assets.validate import repair_part
from assemlm.config import PROJECT_ROOT, load_params


def params_with_sources(sources, categories=("peg_in_hole",)):
    return load_params(
        PROJECT_ROOT / "params.yaml",
        overrides={
            "assets.procedural.categories": list(categories),
            "assets.procedural.instances_per_category": 1,
            "assets.sources": sources,
        },
    )


def test_missing_optional_source_is_skipped_and_reported(tmp_path: Path):
    params = params_with_sources([{"adapter": "folder", "path": "nowhere", "required": False}])
    report = ingest(params, tmp_path / "store", progress=False, workdir=tmp_path)
    assert [a.id for a in report.accepted] == ["peg_in_hole_00000"]
    assert [s.source for s in report.skipped_sources] == ["folder"]
    assert "Skipped sources" in (tmp_path / "store" / "report.md").read_text()
    assert report.summary()["sources_skipped"] == 1


def test_missing_required_source_stops_with_its_path(tmp_path: Path):
    params = params_with_sources([{"adapter": "folder", "path": "nowhere"}])
    with pytest.raises(AdapterError, match="nowhere"):
        ingest(params, tmp_path / "store", progress=False, workdir=tmp_path)


def test_double_sided_mesh_is_repaired_to_one_outward_side():
    box = trimesh.creation.box()
    doubled = trimesh.Trimesh(box.vertices, np.concatenate([box.faces, box.faces[:, ::-1]]), process=False)
    repaired, repairs = repair_part(doubled)
    assert len(repaired.faces) == len(box.faces)
    assert repaired.is_watertight and repaired.is_winding_consistent
    assert repaired.volume == pytest.approx(box.volume)
    assert any("duplicate faces" in r for r in repairs)


def test_inside_out_mesh_is_inverted():
    box = trimesh.creation.box()
    inside_out = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    repaired, repairs = repair_part(inside_out)
    assert repaired.volume == pytest.approx(box.volume) and repairs == ["inverted all faces (normals pointed inwards)"]


def test_worker_count_does_not_change_the_store(tmp_path: Path):
    def tree(root: Path) -> dict[str, bytes]:
        return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}

    for workers in (1, 2):
        params = load_params(
            PROJECT_ROOT / "params.yaml",
            overrides={
                "assets.procedural.categories": ["peg_in_hole", "four_leg_table"],
                "assets.sources": [],
                "assets.procedural.instances_per_category": 3,
                "assets.workers": workers,
            },
        )
        ingest(params, tmp_path / f"w{workers}", progress=False, workdir=tmp_path)
    assert tree(tmp_path / "w1") == tree(tmp_path / "w2")


def test_first_instance_of_a_real_task_set_is_the_reference_object():
    from assemlm.assets.adapters import ADAPTERS
    from assemlm.assets.procedural import GENERATORS

    params = params_with_sources([], categories=("insert_plug",))
    adapter = ADAPTERS["procedural"]
    first, second = adapter.discover(
        Path("."), params.assets.procedural.model_copy(update={"instances_per_category": 2}), 0
    )
    reference = GENERATORS["insert_plug"].build(None)
    loaded = adapter.load(first, params.assets.procedural)
    for (_, a), (_, b) in zip(loaded.parts, reference):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    other = adapter.load(second, params.assets.procedural)
    assert not all(np.array_equal(a.vertices, b.vertices) for (_, a), (_, b) in zip(other.parts, reference))
