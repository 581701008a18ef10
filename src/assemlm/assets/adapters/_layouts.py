"""Shared pieces of the file-based dataset adapters: walking source folders, loading part
meshes with errors that name the file, units, object ids and category selection.

Conventions every file-based adapter follows (so layouts behave alike):

- Entries whose name starts with ``.`` (``.DS_Store``, ``.git``) and ``__MACOSX`` folders are
  invisible. Everything else is listed in *natural* order: digit runs compare as numbers, so
  ``piece_2`` comes before ``piece_10`` (``00.obj`` ... ``12.obj`` sort as written).
- Object ids are the layout's name tokens joined with ``_``; characters outside
  ``[A-Za-z0-9_.-]`` become ``_``. Two inputs that map to one id are an error of the source.
- A source root that is missing, not a folder, or holds no objects raises
  :class:`AdapterError` naming it; a single broken object raises only when loaded, so it is a
  rejection in the report and never stops the others.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import trimesh
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from assemlm.assets.adapters.base import AdapterError, ObjectRef, Part
from assemlm.assets.archives import ArchiveError, archive_stem, extracted, is_archive
from assemlm.assets.meshio import MESH_SUFFIXES, MeshReadError, is_mesh_file, load_mesh

#: Named length units, in metres.
UNIT_METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
#: A unit: a name of :data:`UNIT_METRES` or a number of metres per source unit.
UnitSpec = Literal["m", "cm", "mm", "inch"] | Annotated[float, Field(gt=0, allow_inf_nan=False)]
#: Characters an object id may not hold (store ids: ``[A-Za-z0-9_.-]``).
_SAFE_ID_CHARS = re.compile(r"[^A-Za-z0-9_.\-]")


class SourceOptions(BaseModel):
    """Base of every file-based adapter's options: unknown keys are errors; ``units`` is the
    source unit (``None``: unknown, then ``scale_m`` is recorded as unknown)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    units: UnitSpec | None = Field(default=None, description="m, cm, mm, inch or metres per unit; null: unknown.")


def metres_per_unit(units: UnitSpec | None) -> float | None:
    """Metres per source unit of ``units`` (``None`` stays unknown)."""
    if units is None:
        return None
    return UNIT_METRES[units] if isinstance(units, str) else float(units)


# ----------------------------------------------------------------------------- folders
def natural_key(name: str) -> tuple:
    """Sort key comparing digit runs as numbers (``piece_2`` < ``piece_10``), then the name."""
    parts = re.split(r"(\d+)", name)
    return tuple((0, int(p), p) if p.isdigit() else (1, 0, p) for p in parts if p), name


def is_hidden(path: Path) -> bool:
    return path.name.startswith(".") or path.name == "__MACOSX"


def visible(folder: Path) -> list[Path]:
    """The visible entries of ``folder`` in natural order."""
    return sorted((p for p in Path(folder).iterdir() if not is_hidden(p)), key=lambda p: natural_key(p.name))


def subfolders(folder: Path) -> list[Path]:
    return [p for p in visible(folder) if p.is_dir()]


def mesh_files(folder: Path) -> list[Path]:
    """The part mesh files directly in ``folder`` (every format of :mod:`assemlm.assets.meshio`)."""
    return [p for p in visible(folder) if p.is_file() and is_mesh_file(p)]


def require_dir(root: Path, adapter: str) -> Path:
    """``root`` when it is an existing folder; else :class:`AdapterError` naming it."""
    root = Path(root)
    if not root.exists():
        raise AdapterError(f"{root}: source folder not found (adapter {adapter!r})")
    if not root.is_dir():
        raise AdapterError(f"{root}: not a folder (adapter {adapter!r} reads a folder of objects)")
    return root


def no_objects(root: Path, adapter: str, layout: str) -> AdapterError:
    return AdapterError(f"{root}: no objects found for adapter {adapter!r} (expected layout: {layout})")


def is_archive_file(path: Path) -> bool:
    """An existing file with an archive name ending (a folder called ``x.zip`` is a folder)."""
    return is_archive(path) and Path(path).is_file()


def content_root(folder: Path) -> Path:
    """The folder an extracted archive's object lives in: its only visible entry when that is a
    folder (``chair.zip`` holding ``chair/...``), else ``folder`` itself."""
    entries = visible(folder)
    return entries[0] if len(entries) == 1 and entries[0].is_dir() else folder


@dataclass(frozen=True)
class Entry:
    """One object found by :func:`object_entries`: a folder or an archive, and the name of the
    group folder above it (``None`` in the flat layout)."""

    path: Path
    group: str | None

    @property
    def is_archive(self) -> bool:
        return is_archive_file(self.path)

    @property
    def name(self) -> str:
        return archive_stem(self.path) if self.is_archive else self.path.name


def object_entries(root: Path, is_object: Callable[[Path], bool], archives: bool = False) -> list[Entry]:
    """Objects under ``root`` in the flat (``<object>/``) or nested (``<group>/<object>/``)
    layout, mixed freely: a folder that ``is_object`` is an object; any other folder is a group
    whose subfolders (and, with ``archives``, archive files) are objects whether or not they
    look like one (so an empty object folder is loaded, and rejected with its reason). Archive
    files directly under ``root`` are objects too when ``archives`` is set."""
    found: list[Entry] = []
    for entry in visible(root):
        if entry.is_dir():
            if is_object(entry):
                found.append(Entry(entry, None))
                continue
            children = [c for c in visible(entry) if c.is_dir() or (archives and is_archive_file(c))]
            found += [Entry(c, entry.name) for c in children] or [Entry(entry, None)]
        elif archives and is_archive_file(entry):
            found.append(Entry(entry, None))
    return found


# ----------------------------------------------------------------------------- ids
def safe_id(*tokens: str) -> str:
    """The object id made of ``tokens`` (see the module docstring)."""
    joined = "_".join(t for t in tokens if t)
    cleaned = _SAFE_ID_CHARS.sub("_", joined).lstrip("._-")
    if not cleaned:
        raise AdapterError(f"no usable object id from the names {list(tokens)}")
    return cleaned


def unique_refs(refs: list[ObjectRef], root: Path) -> list[ObjectRef]:
    """``refs`` unchanged when their ids are unique; else :class:`AdapterError` naming both."""
    seen: dict[str, ObjectRef] = {}
    for ref in refs:
        if ref.object_id in seen:
            raise AdapterError(
                f"{root}: {seen[ref.object_id].path} and {ref.path} both give the object id "
                f"{ref.object_id!r}; rename one of them"
            )
        seen[ref.object_id] = ref
    return refs


def select_categories(refs: Iterable[ObjectRef], categories: list[str]) -> list[ObjectRef]:
    """The refs whose category is in ``categories`` (all of them when it is empty)."""
    wanted = set(categories)
    return [r for r in refs if not wanted or r.category in wanted]


# ----------------------------------------------------------------------------- parts
def load_part(path: Path, shown_as: Callable[[Path], str] | None = None) -> trimesh.Trimesh:
    """The mesh in ``path``; a :class:`~assemlm.assets.meshio.MeshReadError` becomes an
    :class:`AdapterError` naming the file (as ``shown_as`` renders it, e.g. inside an archive)."""
    try:
        return load_mesh(path)
    except MeshReadError as exc:
        message = str(exc)
        if shown_as and message.startswith(str(path)):
            message = shown_as(path) + message[len(str(path)) :]
        raise AdapterError(message) from None


def load_parts(
    files: list[Path], names: list[str] | None = None, shown_as: Callable[[Path], str] | None = None
) -> list[Part]:
    """``(name, mesh)`` per file (default name: the file stem), in the given order."""
    names = names if names is not None else [f.stem for f in files]
    return [(name, load_part(f, shown_as)) for name, f in zip(names, files, strict=True)]


def union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """One mesh holding every triangle of ``meshes`` (vertices and faces kept as given)."""
    return meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)


def require_meshes(folder: Path, files: list[Path], shown: str | None = None) -> list[Path]:
    """``files`` when there is at least one; else :class:`AdapterError` naming the folder."""
    if not files:
        raise AdapterError(f"{shown or folder}: no part meshes in the folder (formats: {', '.join(MESH_SUFFIXES)})")
    return files


# ----------------------------------------------------------------------------- metadata
def key_path(loc: tuple, data: object) -> str:
    """The dotted key of an error location in ``data``, without pydantic's union-branch tags
    (only the parts that are real keys or indices of the input are kept)."""
    path, node = [], data
    for item in loc:
        if isinstance(node, dict) and item in node:
            path.append(str(item))
            node = node[item]
        elif isinstance(node, list) and isinstance(item, int) and 0 <= item < len(node):
            path.append(str(item))
            node = node[item]
    return ".".join(path) or "(top level)"


def validation_message(path: str, err: ValidationError, data: object) -> str:
    """One line per bad key of the metadata mapping ``data`` read from ``path``, each naming
    the file and the key (the alternatives of a union joined with ``or``)."""
    problems: dict[str, list[str]] = {}
    for e in err.errors():
        problem = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
        problems.setdefault(key_path(e["loc"], data), []).append(problem)
    return "; ".join(f"{path}: key {key!r}: {' or '.join(dict.fromkeys(p))}" for key, p in problems.items())


# ----------------------------------------------------------------------------- opening
@dataclass(frozen=True)
class OpenedObject:
    """An object's files ready to read: ``folder`` holds them; ``shown_as`` names a file in
    messages (inside an archive: ``<archive>!<member>``)."""

    folder: Path
    shown_as: Callable[[Path], str] | None = None

    def show(self, path: Path) -> str:
        return self.shown_as(path) if self.shown_as else str(path)


@contextmanager
def opened(path: Path) -> Iterator[OpenedObject]:
    """The object folder ``path``, or the archive ``path`` safely extracted into a temporary
    folder (removed on exit); an unsafe or unreadable archive raises :class:`AdapterError`."""
    path = Path(path)
    if not is_archive_file(path):
        yield OpenedObject(path)
        return
    try:
        with extracted(path) as tmp:
            yield OpenedObject(content_root(tmp), lambda p: f"{path}!{Path(p).relative_to(tmp).as_posix()}")
    except ArchiveError as exc:
        raise AdapterError(str(exc)) from None
