"""IKEA-Manuals-at-Work (Liu et al., NeurIPS 2024 D&B), the zero-shot source.

Layout of the dataset's ``data/parts/`` folder, either as published or flattened::

    <Category>/<piece>/NN.obj     published: Bench/sjalland/00.obj   -> id bench_sjalland
    <category>_<piece>/NN.obj     flattened: bench_sjalland/00.obj   -> id bench_sjalland

Both give the same object id (``<category>_<piece>``, lower-case category), so a piece keeps
its id whichever way it was copied. Each ``NN.obj`` is one part, already in the assembled
configuration; parts are taken in natural file order. Frame: y-up (the dataset's own loader
uses up = [0, 1, 0]); scale arbitrary, so ``scale_m`` is unknown unless the ``units`` option
gives it. No step order is published: contacts decide (DESIGN 3.3). Every object is in the
official ``zeroshot`` split (DESIGN 7: test only).

Category: the ``category`` option when set; else the category folder, or in the flattened
layout the folder name's first ``_`` token, looked up (case-insensitively) in
``category_map`` (default: the dataset's Bench, Chair, Desk, Misc, Shelf, Table). A name not in
the map is a rejection of that piece naming its folder.

Product: the piece name (``lack`` of ``table_lack``), recorded so that the same product is
kept out of training (:mod:`assemlm.bench.splits`).

Missing parts: the part files must be numbered ``00`` .. ``K-1`` without gaps; a gap (``00``,
``01``, ``03``) rejects the piece naming the missing files. Missing *last* parts leave no gap;
the ``expected_parts`` option (object id -> part count, e.g. from the dataset's own part
lists) rejects a piece with fewer files than that.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from assemlm.assets.adapters._layouts import (
    SourceOptions,
    load_parts,
    mesh_files,
    metres_per_unit,
    no_objects,
    object_entries,
    require_dir,
    require_meshes,
    safe_id,
    unique_refs,
)
from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, RawObject

CATEGORIES = ("Bench", "Chair", "Desk", "Misc", "Shelf", "Table")
LICENSE = "CC-BY-4.0"
ATTRIBUTION = (
    "Yunong Liu, Cristobal Eyzaguirre, Manling Li, Shubh Khanna, Juan Carlos Niebles, Vineeth Ravi, "
    "Saumitra Mishra, Weiyu Liu, Jiajun Wu (IKEA-Manuals-at-Work, NeurIPS 2024 D&B)"
)
LAYOUT = "<Category>/<piece>/NN.obj or <category>_<piece>/NN.obj"


class Options(SourceOptions):
    category: str | None = Field(default=None, min_length=1, description="One category for every piece.")
    category_map: dict[str, str] = Field(
        default={c.lower(): c for c in CATEGORIES},
        description="Category folder name or first name token (lower case) -> category.",
    )
    expected_parts: dict[str, int] = Field(
        default={}, description="Object id -> its number of parts; a piece with fewer part files is rejected."
    )


def category_token(ref_group: str | None, folder: Path) -> str:
    """The name that decides the category: the category folder, else the first ``_`` token."""
    return ref_group if ref_group is not None else folder.name.split("_", 1)[0]


def product_name(group: str | None, folder: Path) -> str:
    """The piece (product) name in lower case: ``lack`` of ``Table/lack`` or ``table_lack``."""
    name = folder.name if group is not None else folder.name.split("_", 1)[-1]
    return name.lower()


def missing_part_files(files: list[Path], expected: int | None) -> list[str]:
    """The part file names missing from ``NN.<ext>`` numbering (gaps, and parts short of
    ``expected``); raises :class:`AdapterError` for a part file not named by its number."""
    numbers = []
    for f in files:
        if not f.stem.isdigit():
            raise AdapterError(
                f"{f}: part files of an IKEA-Manual piece are named by their number (00.obj, 01.obj, ...)"
            )
        numbers.append(int(f.stem))
    width = len(files[0].stem)
    count = max(max(numbers) + 1, expected or 0)
    return [f"{i:0{width}d}{files[0].suffix}" for i in range(count) if i not in set(numbers)]


def object_id(group: str | None, folder: Path) -> str:
    """``<category>_<piece>``, the same in the published and the flattened layout."""
    return safe_id(group.lower(), folder.name) if group is not None else safe_id(folder.name)


class IkeaManualAdapter(Adapter):
    name = "ikea_manual"
    Options = Options

    def discover(self, root: Path, options: Options, seed: int) -> list[ObjectRef]:
        root = require_dir(root, self.name)
        refs = []
        for entry in object_entries(root, lambda p: bool(mesh_files(p))):
            token = category_token(entry.group, entry.path)
            category = options.category or options.category_map.get(token.lower(), token)
            key = (token, product_name(entry.group, entry.path))
            refs.append(ObjectRef(object_id(entry.group, entry.path), category, entry.path, key=key))
        if not refs:
            raise no_objects(root, self.name, LAYOUT)
        return unique_refs(refs, root)

    def category(self, ref: ObjectRef, options: Options) -> str:
        if options.category:
            return options.category
        token = ref.key[0]
        found = options.category_map.get(token.lower())
        if found is None:
            raise AdapterError(
                f"{ref.path}: category name {token!r} is not in category_map "
                f"({sorted(options.category_map)}); add it there or set the category option"
            )
        return found

    def load(self, ref: ObjectRef, options: Options) -> RawObject:
        category = self.category(ref, options)
        files = require_meshes(ref.path, mesh_files(ref.path))
        missing = missing_part_files(files, options.expected_parts.get(ref.object_id))
        if missing:
            raise AdapterError(f"{ref.path}: missing part files {missing} (a piece must hold every part)")
        return RawObject(
            object_id=ref.object_id,
            category=category,
            macro_category="furniture",
            parts=load_parts(files),
            up="y",
            metres_per_unit=metres_per_unit(options.units),
            license=LICENSE,
            attribution=ATTRIBUTION,
            files=[str(f) for f in files],
            split="zeroshot",
            product=ref.key[1],
        )


ADAPTER = IkeaManualAdapter()
