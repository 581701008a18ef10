"""The asset store (DESIGN 7): ``<store_root>/<source>/<object_id>/``.

Each object directory holds ``object.json`` (an :class:`ObjectRecord`) and one binary PLY
mesh per part, in the object's canonical frame (canonical units, DESIGN 3.1), in the
assembled configuration. ``scale_m`` gives metres per canonical unit.

Meshes are written as little-endian binary PLY with float64 vertices and int32 triangle
indices by :func:`ply_bytes` (trimesh's exporter rounds vertices to float32, which would
break the exact canonical-frame invariants on read). Output is byte-deterministic.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from assemlm.geometry.frames import UpAxis

OBJECT_JSON = "object.json"
MESH_SUFFIX = ".ply"
#: Ids, sources and part file names: a plain name (no path separators, no leading dot).
SAFE_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$"

MacroCategory = Literal["daily", "furniture", "fragment"]


class AssetStoreError(ValueError):
    """A store object that cannot be read or written; the message names the file."""


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PartRecord(_Record):
    """One part: its mesh file (a bare name inside the object directory) and its name."""

    file: str = Field(pattern=SAFE_NAME)
    name: str = Field(min_length=1)


class ObjectRecord(_Record):
    """The content of ``object.json``."""

    id: str = Field(pattern=SAFE_NAME)
    source: str = Field(pattern=SAFE_NAME)
    category: str = Field(min_length=1)
    macro_category: MacroCategory
    license: str
    attribution: str
    scale_m: float | None = Field(
        gt=0, allow_inf_nan=False, description="Metres per canonical unit; null when the source has no unit."
    )
    original_up: UpAxis
    split: Literal["train", "test", "zeroshot"] | None = Field(
        default=None, description="The source's official split; null: by object hash (DESIGN 7)."
    )
    order: list[int] | None = Field(
        default=None, description="Explicit assembly order (part indices); wins over contacts."
    )
    product: str | None = Field(
        default=None,
        min_length=1,
        description="The real product modelled (lower case, e.g. 'lack'); null: none.",
    )
    parts: list[PartRecord] = Field(min_length=2)

    @model_validator(mode="after")
    def _consistent(self) -> ObjectRecord:
        files = [p.file for p in self.parts]
        if len(set(files)) != len(files):
            raise ValueError(f"part files listed twice: {files}")
        if self.order is not None and sorted(self.order) != list(range(len(self.parts))):
            raise ValueError(f"order must be a permutation of 0..{len(self.parts) - 1}, got {self.order}")
        return self


def part_file_name(index: int) -> str:
    """The store's file name for part ``index``: ``part_00.ply``, ``part_01.ply``, ..."""
    return f"part_{index:02d}{MESH_SUFFIX}"


def object_dir(store_root: Path, source: str, object_id: str) -> Path:
    """``<store_root>/<source>/<object_id>``."""
    return Path(store_root) / source / object_id


# ----------------------------------------------------------------------------- PLY
_PLY_HEADER = (
    "ply\n"
    "format binary_little_endian 1.0\n"
    "comment assemlm asset store part\n"
    "element vertex {n_vertices}\n"
    "property double x\n"
    "property double y\n"
    "property double z\n"
    "element face {n_faces}\n"
    "property list uchar int vertex_indices\n"
    "end_header\n"
)
_PLY_FACE = np.dtype([("count", "u1"), ("index", "<i4", (3,))])


def ply_bytes(mesh: trimesh.Trimesh) -> bytes:
    """Binary PLY of a triangle mesh: (V, 3) float64 vertices, (F, 3) int32 faces, nothing else.

    Raises ``ValueError`` for non-(V, 3) vertices, non-triangle faces or indices out of range.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"face indices out of range for {len(vertices)} vertices")
    packed = np.zeros(len(faces), dtype=_PLY_FACE)
    packed["count"] = 3
    packed["index"] = faces
    header = _PLY_HEADER.format(n_vertices=len(vertices), n_faces=len(faces))
    return header.encode("ascii") + vertices.astype("<f8").tobytes() + packed.tobytes()


def record_json(record: ObjectRecord) -> str:
    """The canonical ``object.json`` text (field order of the model, 2-space indent)."""
    return json.dumps(record.model_dump(mode="json"), indent=2) + "\n"


# ----------------------------------------------------------------------------- write
def _scratch_sibling(final: Path, kind: str) -> Path:
    """A hidden, unique sibling of ``final`` (skipped by :func:`iter_object_dirs`)."""
    return final.parent / f".{final.name}.{kind}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _swap_in(new: Path, final: Path) -> None:
    """Move the complete directory ``new`` to ``final``; an old ``final`` is removed only
    once ``new`` is in place (and is put back if that move fails)."""
    if not final.exists():
        os.rename(new, final)
        return
    old = _scratch_sibling(final, "old")
    os.rename(final, old)
    try:
        os.rename(new, final)
    except BaseException:
        os.rename(old, final)
        raise
    shutil.rmtree(old)


def write_object(store_root: Path, record: ObjectRecord, meshes: list[trimesh.Trimesh]) -> Path:
    """Write one object to ``<store_root>/<record.source>/<record.id>/`` and return that path.

    ``meshes[i]`` is part ``i`` in canonical units, saved under ``record.parts[i].file``
    (which must end in ``.ply``). Everything is written into a hidden temporary sibling that
    is renamed into place only when complete, so a failure leaves any previous version intact.
    """
    record = ObjectRecord.model_validate(record.model_dump())
    if len(meshes) != len(record.parts):
        raise ValueError(f"{record.id}: {len(meshes)} meshes for {len(record.parts)} parts")
    bad = [p.file for p in record.parts if not p.file.endswith(MESH_SUFFIX)]
    if bad:
        raise ValueError(f"{record.id}: part files must end in {MESH_SUFFIX}: {bad}")
    final = object_dir(store_root, record.source, record.id)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _scratch_sibling(final, "tmp")
    tmp.mkdir()
    try:
        for part, mesh in zip(record.parts, meshes):
            (tmp / part.file).write_bytes(ply_bytes(mesh))
        (tmp / OBJECT_JSON).write_text(record_json(record))
        _swap_in(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


# ----------------------------------------------------------------------------- read
def _schema_error(path: Path, err: ValidationError) -> AssetStoreError:
    lines = [f"{path}: invalid object record"]
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<root>"
        msg = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
        lines.append(f"  {key}: {msg}")
    return AssetStoreError("\n".join(lines))


def read_record(object_dir: Path) -> ObjectRecord:
    """Parse and validate ``<object_dir>/object.json``; errors name the file and the key."""
    path = Path(object_dir) / OBJECT_JSON
    if not path.is_file():
        raise AssetStoreError(f"{path}: missing {OBJECT_JSON}")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise AssetStoreError(f"{path}: not valid JSON: {exc}") from None
    try:
        record = ObjectRecord.model_validate(data)
    except ValidationError as err:
        raise _schema_error(path, err) from None
    if record.id != path.parent.name:
        raise AssetStoreError(f"{path}: id {record.id!r} does not match its directory")
    return record


def read_mesh(path: Path) -> trimesh.Trimesh:
    """One part mesh, loaded with ``process=False`` (vertices exactly as written)."""
    path = Path(path)
    if not path.is_file():
        raise AssetStoreError(f"{path}: missing mesh file")
    try:
        mesh = trimesh.load(path, file_type=path.suffix.lstrip("."), process=False, force="mesh")
    except Exception as exc:  # trimesh raises many kinds for a bad file
        raise AssetStoreError(f"{path}: unreadable mesh: {type(exc).__name__}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise AssetStoreError(f"{path}: not a triangle mesh ({type(mesh).__name__})")
    return mesh


def read_object(object_dir: Path) -> tuple[ObjectRecord, list[trimesh.Trimesh]]:
    """The record and the part meshes (canonical units, part order) of one stored object."""
    record = read_record(object_dir)
    return record, [read_mesh(Path(object_dir) / p.file) for p in record.parts]


def iter_object_dirs(store_root: Path) -> list[Path]:
    """Every ``<source>/<object_id>`` directory holding an ``object.json``, sorted; hidden
    (temporary) directories are skipped. An absent store gives ``[]``."""
    root = Path(store_root)
    if not root.is_dir():
        return []
    found = [
        p.parent
        for p in root.glob(f"*/*/{OBJECT_JSON}")
        if not p.parent.name.startswith(".") and not p.parent.parent.name.startswith(".")
    ]
    return sorted(found)
