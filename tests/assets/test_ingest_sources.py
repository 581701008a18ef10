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


def one_good_one_broken(root: Path) -> None:
    """A folder source of two objects: ``good`` (two stacked boxes) and ``broken`` (a part
    file that is not a mesh)."""
    from tests.assets.fixtures_folder import tower, write_parts

    write_parts(root / "good", ["a.obj", "b.obj"], tower([(1.0, 1.0, 1.0), (1.0, 1.0, 1.0)]))
    (root / "broken").mkdir(parents=True)
    (root / "broken" / "a.obj").write_text("this is not a mesh\n")
    write_parts(root / "broken", ["b.obj"], tower([(1.0, 1.0, 1.0)]))


def test_rejections_are_told_on_the_terminal_and_can_fail_the_stage(tmp_path: Path, monkeypatch, caplog):
    """The counts and the commonest reason reach the log; past ``--max-rejected`` ingest
    fails after writing its report, naming the count and the report."""
    import logging

    from assemlm.emptiness import MAX_REJECTED_ENV, TooManyRejectedError

    one_good_one_broken(tmp_path / "input")
    params = params_with_sources([{"adapter": "folder", "path": "input", "source": "mine"}])
    caplog.set_level(logging.INFO, logger="assemlm")
    report = ingest(params, tmp_path / "store", progress=False, workdir=tmp_path)
    assert [r.object_id for r in report.rejected] == ["broken"]
    assert "2 objects accepted, 1 rejected" in caplog.text and "rejected x1  mine:" in caplog.text
    for allowed in ("1", "34%"):  # 1 of 3 objects passes both
        monkeypatch.setenv(MAX_REJECTED_ENV, allowed)
        ingest(params, tmp_path / "store", progress=False, workdir=tmp_path)
    for limit in ("0", "33%"):
        monkeypatch.setenv(MAX_REJECTED_ENV, limit)
        (tmp_path / "store" / "report.md").unlink()
        with pytest.raises(TooManyRejectedError, match=r"1 of 3 objects rejected, more than the 0 allowed.*report\.md"):
            ingest(params, tmp_path / "store", progress=False, workdir=tmp_path)
        assert (tmp_path / "store" / "report.md").is_file()  # written before the refusal
    monkeypatch.setenv(MAX_REJECTED_ENV, "many")
    with pytest.raises(TooManyRejectedError, match="expected a count"):
        ingest(params, tmp_path / "store", progress=False, workdir=tmp_path)


def test_max_rejected_flag_exits_non_zero(tmp_path: Path, monkeypatch):
    from assemlm.cli import main
    from assemlm.config import write_overrides

    one_good_one_broken(tmp_path / "input")
    (tmp_path / "params.yaml").write_text((PROJECT_ROOT / "params.yaml").read_text())
    write_overrides(
        tmp_path / "params.yaml",
        {
            "assets.procedural.categories": ["peg_in_hole"],
            "assets.procedural.instances_per_category": 1,
            "assets.sources": [{"adapter": "folder", "path": "input", "source": "mine"}],
        },
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("ASSEMLM_MAX_REJECTED", raising=False)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    assert main(["-q", "ingest", "--max-rejected", "0"]) == 1
    assert (tmp_path / "data/assets/report.md").is_file()
    assert main(["-q", "ingest", "--max-rejected", "1"]) == 0
