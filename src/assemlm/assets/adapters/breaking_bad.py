"""Breaking Bad (Sellán et al., NeurIPS 2022 D&B): fractured objects, decompressed layout.

The source root is one subset folder of the decompressed dataset (``everyday/``,
``artifact/`` or ``other/``)::

    <category>/<object>/fractured_<k>/piece_<j>.obj     everyday: category folders
    <category>/<object>/mode_<k>/piece_<j>.obj
    <object>/fractured_<k>/piece_<j>.obj                 artifact, other: no category level

``fracture_<k>`` (the spelling of the dataset README's decompressed tree) counts as
``fractured_<k>``. Each fracture folder is one object with id ``<category>_<object>_<k>``
(``<category>_<object>_mode_<k>`` for modes); its ``piece_<j>`` meshes, in ``j`` order, are the
parts (already assembled, any other file is ignored); macro category ``fragment``. Without a
category level the category is the ``category`` option, default the root folder's name.

Frame: the ``up`` option, default ``y``. The dataset does not state an up axis; the everyday
objects keep the orientation of their ShapeNet/PartNet base meshes (ids are ShapeNet hashes),
which is y-up. The artifact/other base meshes come from Thingi10K (3D-printing models,
usually z-up): set ``up: z`` for those subsets. Unit: unknown (the base meshes are normalized).

Official splits: ``split_files`` maps a split list file (path relative to the root, e.g.
``../data_split/everyday.train.txt``) to ``train`` or ``test`` (use ``test`` for ``*.val.txt``).
A line such as ``everyday/BeerBottle/<object>/fractured_0`` names one fracture (matched on its
last three components: category or subset folder, object, fracture); a line ending at the
object names all of that object's fractures. Objects in no list get the hash split.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pydantic import Field

from assemlm.assets.adapters._layouts import (
    SourceOptions,
    UnitSpec,
    load_parts,
    mesh_files,
    metres_per_unit,
    no_objects,
    require_dir,
    require_meshes,
    safe_id,
    select_categories,
    subfolders,
    unique_refs,
)
from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, OfficialSplit, RawObject
from assemlm.geometry.frames import UpAxis

FRACTURE_DIR = re.compile(r"^(fractured|fracture|mode)_(\d+)$")
PIECE_FILE = re.compile(r"^piece_(\d+)$")
LICENSE = "Breaking Bad dataset terms (see breaking-bad-dataset.github.io; base meshes: PartNet/ShapeNet, Thingi10K)"
ATTRIBUTION = "Silvia Sellán, Yun-Chun Chen, Ziyi Wu, Animesh Garg, Alec Jacobson (Breaking Bad, NeurIPS 2022 D&B)"
LAYOUT = "<category>/<object>/{fractured,mode}_<k>/piece_<j>.obj or <object>/fractured_<k>/piece_<j>.obj"

FractureKind = Literal["fractured", "mode"]
#: Turns a cut folder name into the object id suffix (``None``: not a cut folder, skipped).
CutName = Callable[[str], "str | None"]


class Options(SourceOptions):
    up: UpAxis = "y"
    kinds: list[FractureKind] = Field(default=["fractured", "mode"], min_length=1)
    max_per_object: int | None = Field(
        default=None, ge=1, description="Keep the lowest-k fractures per object and kind."
    )
    categories: list[str] = Field(default=[], description="Categories to ingest; [] for all.")
    category: str | None = Field(default=None, min_length=1, description="Category without a category level.")
    split_files: dict[str, OfficialSplit] = Field(
        default={}, description="Split list file (relative to the root) -> split."
    )


@dataclass(frozen=True)
class Cut:
    """One cut (fracture) folder: ``group`` is the category folder (the root folder's name
    without a category level), ``obj`` the object folder, ``suffix`` the id suffix."""

    path: Path
    group: str
    category: str
    obj: str
    suffix: str

    @property
    def object_id(self) -> str:
        return safe_id(self.category, self.obj, self.suffix)


def fracture_suffix(name: str) -> str | None:
    """Id suffix of a Breaking Bad cut folder: ``<k>`` (fractured) or ``mode_<k>``; ``None``
    for any other folder name."""
    match = FRACTURE_DIR.match(name)
    if match is None:
        return None
    return f"mode_{match[2]}" if match[1] == "mode" else match[2]


def fracture_kind(cut: Cut) -> FractureKind:
    return "mode" if cut.suffix.startswith("mode_") else "fractured"


def cuts_of(obj: Path, group: str, category: str, cut_name: CutName) -> list[Cut]:
    """The cut folders of one object folder, in natural order."""
    return [
        Cut(c, group, category, obj.name, suffix) for c in subfolders(obj) if (suffix := cut_name(c.name)) is not None
    ]


def find_cuts(root: Path, cut_name: CutName, flat_category: str | None = None, flat: bool = True) -> list[Cut]:
    """Every cut under ``root``: ``<category>/<object>/<cut>/``, and with ``flat`` also
    ``<object>/<cut>/`` (a top folder holding cut folders itself; category ``flat_category``,
    default the root folder's name)."""
    cuts: list[Cut] = []
    for top in subfolders(root):
        own = cuts_of(top, root.name, flat_category or root.name, cut_name) if flat else []
        if own:
            cuts += own
            continue
        for obj in subfolders(top):
            cuts += cuts_of(obj, top.name, top.name, cut_name)
    return cuts


def piece_files(folder: Path) -> list[Path]:
    """The ``piece_<j>`` meshes of a cut folder, in ``j`` order."""
    return [f for f in mesh_files(folder) if PIECE_FILE.match(f.stem)]


# ----------------------------------------------------------------------------- splits
def canonical_cut(name: str) -> str:
    """``fracture_<k>`` -> ``fractured_<k>`` (both spellings appear in the dataset)."""
    match = FRACTURE_DIR.match(name)
    return f"fractured_{match[2]}" if match and match[1] == "fracture" else name


def read_split_lists(root: Path, split_files: dict[str, OfficialSplit]) -> dict[tuple[str, ...], OfficialSplit]:
    """Split per listed fracture ``(group, object, cut)`` and per listed object ``(group,
    object)``; a name listed in two different splits is an error naming the file."""
    table: dict[tuple[str, ...], OfficialSplit] = {}
    for rel, split in sorted(split_files.items()):
        path = root / rel
        if not path.is_file():
            raise AdapterError(f"{path}: split list not found (option split_files)")
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            parts = [canonical_cut(p) for p in line.strip().replace("\\", "/").split("/") if p]
            size = 3 if parts and FRACTURE_DIR.match(parts[-1]) else 2
            if len(parts) < size:
                continue
            key = tuple(parts[-size:])
            if table.get(key, split) != split:
                raise AdapterError(f"{path}:{number}: {line.strip()!r} is also listed in the {table[key]} split")
            table[key] = split
    return table


def official_split(cut: Cut, table: dict[tuple[str, ...], OfficialSplit]) -> OfficialSplit | None:
    key = (cut.group, cut.obj)
    return table.get((*key, canonical_cut(cut.path.name)), table.get(key))


def fracture_order(cuts: list[Cut]) -> list[Cut]:
    """``cuts`` with each object's fractures by kind (fractured, then mode), then by ``k``
    (objects keep their order)."""
    first = {c.path.parent: i for i, c in reversed(list(enumerate(cuts)))}
    return sorted(cuts, key=lambda c: (first[c.path.parent], fracture_kind(c) == "mode", fracture_number(c)))


def fracture_number(cut: Cut) -> int:
    """The ``k`` of ``fractured_<k>`` / ``mode_<k>``."""
    return int(cut.suffix.removeprefix("mode_"))


def keep_lowest(cuts: list[Cut], limit: int | None) -> list[Cut]:
    """At most ``limit`` cuts per object folder and kind, the first ones of ``cuts``."""
    if limit is None:
        return cuts
    counts: dict[tuple[Path, str], int] = {}
    kept = []
    for cut in cuts:
        key = (cut.path.parent, fracture_kind(cut))
        counts[key] = counts.get(key, 0) + 1
        if counts[key] <= limit:
            kept.append(cut)
    return kept


# ----------------------------------------------------------------------------- loading
def load_fragments(
    ref: ObjectRef, up: UpAxis, units: UnitSpec | None, license: str, attribution: str, pieces: int | None = None
) -> RawObject:
    """The fractured object of the cut folder ``ref.path``; ``ref.key`` is its official split.
    ``pieces``: the exact piece count required (``None``: any)."""
    files = require_meshes(ref.path, piece_files(ref.path))
    if pieces is not None and len(files) != pieces:
        raise AdapterError(f"{ref.path}: {len(files)} piece meshes, expected exactly {pieces}")
    return RawObject(
        object_id=ref.object_id,
        category=ref.category,
        macro_category="fragment",
        parts=load_parts(files),
        up=up,
        metres_per_unit=metres_per_unit(units),
        license=license,
        attribution=attribution,
        files=[str(f) for f in files],
        split=ref.key,
    )


class BreakingBadAdapter(Adapter):
    name = "breaking_bad"
    Options = Options

    def discover(self, root: Path, options: Options, seed: int) -> list[ObjectRef]:
        root = require_dir(root, self.name)
        splits = read_split_lists(root, options.split_files)
        cuts = fracture_order(find_cuts(root, fracture_suffix, options.category))
        cuts = [c for c in cuts if fracture_kind(c) in options.kinds]
        refs = [
            ObjectRef(c.object_id, c.category, c.path, key=official_split(c, splits))
            for c in keep_lowest(cuts, options.max_per_object)
        ]
        refs = select_categories(refs, options.categories)
        if not refs:
            raise no_objects(root, self.name, LAYOUT)
        return unique_refs(refs, root)

    def load(self, ref: ObjectRef, options: Options) -> RawObject:
        return load_fragments(ref, options.up, options.units, LICENSE, ATTRIBUTION)


ADAPTER = BreakingBadAdapter()
