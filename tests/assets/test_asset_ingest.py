"""Ingestion: determinism, store content, rejections with their file, stale clean-up."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from assemlm.assets.ingest import ingest, run_stage
from assemlm.assets.procedural import GENERATORS, ProceduralGenerator
from assemlm.assets.store import iter_object_dirs, read_object
from assemlm.config import validate


def params_for(instances: int = 2, categories: list[str] | None = None, seed: int = 0):
    procedural: dict = {"instances_per_category": instances}
    if categories is not None:
        procedural["categories"] = categories
    return validate({"seed": seed, "assets": {"procedural": procedural}})


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_params_byte_identical_tree(tmp_path: Path) -> None:
    ingest(params_for(), tmp_path / "a", progress=False)
    ingest(params_for(), tmp_path / "b", progress=True)
    a, b = tree_bytes(tmp_path / "a"), tree_bytes(tmp_path / "b")
    assert len(a) == 2 + sum(1 + len(json.loads(v)["parts"]) for k, v in a.items() if k.endswith("object.json"))
    assert a == b
    ingest(params_for(seed=1), tmp_path / "c", progress=False)
    assert tree_bytes(tmp_path / "c") != a


def test_store_content_and_report(tmp_path: Path) -> None:
    params = params_for()
    report = ingest(params, tmp_path, progress=False)
    dirs = iter_object_dirs(tmp_path)
    assert [d.relative_to(tmp_path).as_posix() for d in dirs] == sorted(
        f"procedural/{c}_{i:05d}" for c in params.assets.procedural.categories for i in range(2)
    )
    for d in dirs:
        record, meshes = read_object(d)
        assert record.license == "Apache-2.0" and record.original_up == "z"
        assert record.attribution == "AssemLM procedural library"
        points = np.concatenate([m.vertices for m in meshes])
        lo, hi = points.min(axis=0), points.max(axis=0)
        assert abs((hi - lo).max() - 1) < 1e-9 and np.abs(lo[:2] + hi[:2]).max() < 1e-9
        assert abs(lo[2]) < 1e-9
        assert all(m.is_watertight for m in meshes)
    summary = report.summary()
    assert summary["objects_accepted"] == 6 and summary["objects_rejected"] == 0
    assert summary["parts"] == sum(a.n_parts for a in report.accepted)
    assert summary["per_category"]["procedural"]["four_leg_table"] == {"accepted": 2, "rejected": 0}
    assert json.loads((tmp_path / "report.json").read_text())["accepted"][0]["id"] == ("peg_in_hole_00000")
    assert (
        "| four_leg_table_00001 | procedural | four_leg_table | furniture | 5 |" in (tmp_path / "report.md").read_text()
    )


def far_apart(rng: np.random.Generator) -> list[tuple[str, trimesh.Trimesh]]:
    near = trimesh.creation.box(extents=(1, 1, 1))
    far = trimesh.creation.box(extents=(1, 1, 1))
    far.apply_translation((5 + rng.uniform(), 0, 0))
    return [("near", near), ("far", far)]


def explodes(rng: np.random.Generator) -> list[tuple[str, trimesh.Trimesh]]:
    raise RuntimeError("generator bug")


def test_rejections_are_reported_with_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(GENERATORS, "far_apart", ProceduralGenerator("far_apart", "daily", far_apart))
    monkeypatch.setitem(GENERATORS, "explodes", ProceduralGenerator("explodes", "daily", explodes))
    params = params_for(1, ["far_apart", "peg_in_hole", "explodes"])
    report = ingest(params, tmp_path, progress=False)
    assert [a.id for a in report.accepted] == ["peg_in_hole_00000"]
    far, boom = report.rejected
    assert far.object_id == "far_apart_00000" and far.source == "procedural"
    assert far.file.endswith("test_asset_ingest.py")  # the module defining the generator
    assert "disconnected" in far.reason and "'far' (index 1)" in far.reason
    assert boom.reason == "RuntimeError: generator bug"
    assert report.summary()["per_category"]["procedural"]["explodes"] == {"accepted": 0, "rejected": 1}
    text = (tmp_path / "report.md").read_text()
    assert "| procedural | far_apart_00000 |" in text and "disconnected" in text
    assert [d.name for d in iter_object_dirs(tmp_path)] == ["peg_in_hole_00000"]


def test_stale_objects_removed(tmp_path: Path) -> None:
    ingest(params_for(2, ["peg_in_hole"]), tmp_path, progress=False)
    metrics = run_stage(params_for(1, ["peg_in_hole"]), tmp_path)
    store = tmp_path / "data" / "assets"
    assert metrics["objects_accepted"] == 1 and (store / "report.json").is_file()
    ingest(params_for(1, ["peg_in_hole"]), tmp_path, progress=False)
    assert [d.name for d in iter_object_dirs(tmp_path)] == ["peg_in_hole_00000"]
