"""Asset store: round trip, determinism, atomic replace, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pydantic import ValidationError

from assemlm.assets import store
from assemlm.assets.store import (
    AssetStoreError,
    ObjectRecord,
    PartRecord,
    iter_object_dirs,
    read_object,
    write_object,
)


def make_record(object_id: str = "thing_00000", n_parts: int = 2, **changes) -> ObjectRecord:
    fields = dict(
        id=object_id,
        source="procedural",
        category="thing",
        macro_category="daily",
        license="Apache-2.0",
        attribution="tests",
        scale_m=0.123456789012345,
        original_up="z",
        parts=[PartRecord(file=store.part_file_name(i), name=f"p{i}") for i in range(n_parts)],
    )
    fields.update(changes)
    return ObjectRecord(**fields)


def make_meshes(offset: float = 0.0) -> list[trimesh.Trimesh]:
    """Two meshes with vertices that float32 could not hold exactly."""
    a = trimesh.creation.box(extents=(1 / 3, 0.1, 0.7))
    b = trimesh.creation.icosphere(subdivisions=1, radius=np.pi / 10)
    b.apply_translation((0.1 + offset, 1 / 7, 0.4))
    return [a, b]


def test_round_trip_is_exact(tmp_path: Path) -> None:
    record, meshes = make_record(order=[1, 0]), make_meshes()
    path = write_object(tmp_path, record, meshes)
    assert path == tmp_path / "procedural" / "thing_00000"
    assert sorted(p.name for p in path.iterdir()) == ["object.json", "part_00.ply", "part_01.ply"]
    got_record, got = read_object(path)
    assert got_record == record
    for want, have in zip(meshes, got):
        assert have.vertices.dtype == np.float64
        assert np.array_equal(have.vertices, want.vertices)
        assert np.array_equal(have.faces, want.faces)


def test_write_is_byte_deterministic(tmp_path: Path) -> None:
    a = write_object(tmp_path / "a", make_record(), make_meshes())
    b = write_object(tmp_path / "b", make_record(), make_meshes())
    for name in ("object.json", "part_00.ply", "part_01.ply"):
        assert (a / name).read_bytes() == (b / name).read_bytes()


def test_failed_replace_keeps_old_object(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_object(tmp_path, make_record(), make_meshes())
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    real, calls = store.ply_bytes, []

    def fail_on_second_part(mesh: trimesh.Trimesh) -> bytes:
        calls.append(1)
        if len(calls) == 2:
            raise OSError("disk full (simulated)")
        return real(mesh)

    monkeypatch.setattr(store, "ply_bytes", fail_on_second_part)
    with pytest.raises(OSError, match="disk full"):
        write_object(tmp_path, make_record(scale_m=2.0), make_meshes(offset=5.0))
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before
    assert [p.name for p in path.parent.iterdir()] == ["thing_00000"]  # no temporary left


def test_replace_swaps_in_new_object(tmp_path: Path) -> None:
    write_object(tmp_path, make_record(), make_meshes())
    path = write_object(tmp_path, make_record(scale_m=2.0), make_meshes(offset=5.0))
    record, meshes = read_object(path)
    assert record.scale_m == 2.0
    assert np.array_equal(meshes[1].vertices, make_meshes(offset=5.0)[1].vertices)
    assert [p.name for p in path.parent.iterdir()] == ["thing_00000"]


def test_write_checks_mesh_count(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="1 meshes for 2 parts"):
        write_object(tmp_path, make_record(), make_meshes()[:1])


def test_record_rules() -> None:
    with pytest.raises(ValidationError, match="at least 2"):
        make_record(n_parts=1)
    with pytest.raises(ValidationError, match="permutation"):
        make_record(order=[0, 0])
    with pytest.raises(ValidationError, match="macro_category"):
        make_record(macro_category="toys")
    with pytest.raises(ValidationError, match="scale_m"):
        make_record(scale_m=0.0)
    with pytest.raises(ValidationError, match="file"):
        PartRecord(file="../escape.ply", name="x")


def write_json(tmp_path: Path, data: object, raw: str | None = None) -> Path:
    path = write_object(tmp_path, make_record(), make_meshes())
    (path / "object.json").write_text(raw if raw is not None else json.dumps(data))
    return path


@pytest.mark.parametrize(
    ("change", "key", "message"),
    [
        (lambda d: d.pop("scale_m"), "scale_m", "Field required"),
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (lambda d: d.update(original_up="x"), "original_up", "Input should be"),
        (lambda d: d["parts"][1].pop("file"), "parts.1.file", "Field required"),
        (lambda d: d.update(scale_m=-1), "scale_m", "greater than 0"),
    ],
)
def test_schema_errors_name_file_and_key(tmp_path: Path, change, key: str, message: str) -> None:
    data = make_record().model_dump(mode="json")
    change(data)
    path = write_json(tmp_path, data)
    with pytest.raises(AssetStoreError) as info:
        read_object(path)
    text = str(info.value)
    assert str(path / "object.json") in text
    assert f"  {key}: " in text and message in text


def test_invalid_json_names_file(tmp_path: Path) -> None:
    path = write_json(tmp_path, None, raw="{not json")
    with pytest.raises(AssetStoreError, match="object.json: not valid JSON"):
        read_object(path)


def test_missing_object_json(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(AssetStoreError, match="empty/object.json: missing object.json"):
        read_object(tmp_path / "empty")


def test_id_must_match_directory(tmp_path: Path) -> None:
    path = write_json(tmp_path, make_record(object_id="other").model_dump(mode="json"))
    with pytest.raises(AssetStoreError, match="does not match its directory"):
        read_object(path)


def test_missing_and_unreadable_mesh_name_the_file(tmp_path: Path) -> None:
    path = write_object(tmp_path, make_record(), make_meshes())
    (path / "part_01.ply").unlink()
    with pytest.raises(AssetStoreError, match="part_01.ply: missing mesh file"):
        read_object(path)
    (path / "part_01.ply").write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(AssetStoreError, match="part_01.ply: unreadable mesh"):
        read_object(path)


def test_iter_object_dirs_sorted_and_skips_hidden(tmp_path: Path) -> None:
    assert iter_object_dirs(tmp_path / "absent") == []
    for source, object_id in [("zeta", "b"), ("alpha", "z"), ("alpha", "a")]:
        write_object(tmp_path, make_record(object_id=object_id, source=source), make_meshes())
    hidden = tmp_path / "alpha" / ".a.tmp-1-abc"
    hidden.mkdir()
    (hidden / "object.json").write_text("{}")
    found = [p.relative_to(tmp_path).as_posix() for p in iter_object_dirs(tmp_path)]
    assert found == ["alpha/a", "alpha/z", "zeta/b"]
