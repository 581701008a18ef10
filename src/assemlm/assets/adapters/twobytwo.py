"""TwoByTwo / 2BY2 (Qi et al., CVPR 2025): pairwise object assembly, two parts per object.

ASSUMED layout (the dataset is released by request form; this follows the authors' public
code, ``data_util/generate_urdf.py``, which reads ``insert_flower/1/partA_new.obj`` and writes
``vhacd_partA_new.obj`` and ``partA.urdf`` beside it; tested on fixtures only, not on the
released files)::

    <task>/<pair>/partA[_new].<mesh>, partB[_new].<mesh>   (+ vhacd_*, *.urdf: ignored)
    <pair>/...                                               (no task level: category option)

Each pair folder is one object with id ``<task>_<pair>``, category ``<task>`` (without a task
level: the ``category`` option, default the root folder's name), macro ``daily``. Its part
meshes (any mesh format; files whose name starts with ``vhacd`` or ``collision`` are
collision proxies and skipped) are the two parts in their assembled pose, named by the file
stem; where both ``partA.obj`` and ``partA_new.obj`` exist the ``_new`` mesh (the authors'
corrected release) is used and the choice is recorded. A pair folder without exactly two parts
is rejected. Frame: ``up`` option, default ``z`` (the meshes feed z-up simulators); unit:
``units`` option, default unknown.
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
    safe_id,
    select_categories,
    unique_refs,
)
from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, RawObject
from assemlm.geometry.frames import UpAxis

PROXY_PREFIXES = ("vhacd", "collision")
NEW_SUFFIX = "_new"
PARTS = 2
LICENSE = "2BY2 dataset terms (request form; see tea-lab.github.io/TwoByTwo)"
ATTRIBUTION = "Yu Qi, Yuanchen Ju, Tianming Wei, Chi Chu, Lawson L.S. Wong, Huazhe Xu (Two by Two, CVPR 2025)"
LAYOUT = "<task>/<pair>/partA[_new].obj, partB[_new].obj"


class Options(SourceOptions):
    up: UpAxis = "z"
    categories: list[str] = Field(default=[], description="Tasks to ingest; [] for all.")
    category: str | None = Field(default=None, min_length=1, description="Category without a task level.")


def part_meshes(folder: Path) -> tuple[list[Path], list[str]]:
    """The pair's part files (``_new`` winning over its plain twin) and the choices made."""
    chosen: dict[str, Path] = {}
    changes = []
    for path in mesh_files(folder):
        if path.name.lower().startswith(PROXY_PREFIXES):
            continue
        stem = path.stem.removesuffix(NEW_SUFFIX)
        if stem in chosen:
            old, new = sorted([chosen[stem], path], key=lambda p: p.stem.endswith(NEW_SUFFIX))
            if old.stem.endswith(NEW_SUFFIX) or not new.stem.endswith(NEW_SUFFIX):
                raise AdapterError(f"{folder}: two meshes for part {stem!r}: {old.name} and {new.name}")
            changes.append(f"part {stem!r}: used {new.name} (corrected release) instead of {old.name}")
            path = new
        chosen[stem] = path
    return list(chosen.values()), changes


class TwoByTwoAdapter(Adapter):
    name = "twobytwo"
    Options = Options

    def discover(self, root: Path, options: Options, seed: int) -> list[ObjectRef]:
        root = require_dir(root, self.name)
        flat_category = options.category or root.name
        refs = [
            ObjectRef(safe_id(e.group or "", e.name), e.group or flat_category, e.path)
            for e in object_entries(root, lambda p: bool(mesh_files(p)))
        ]
        refs = select_categories(refs, options.categories)
        if not refs:
            raise no_objects(root, self.name, LAYOUT)
        return unique_refs(refs, root)

    def load(self, ref: ObjectRef, options: Options) -> RawObject:
        files, changes = part_meshes(ref.path)
        if len(files) != PARTS:
            raise AdapterError(
                f"{ref.path}: {len(files)} part meshes ({[f.name for f in files]}), expected exactly {PARTS}"
            )
        return RawObject(
            object_id=ref.object_id,
            category=ref.category,
            macro_category="daily",
            parts=load_parts(files, [f.stem.removesuffix(NEW_SUFFIX) for f in files]),
            up=options.up,
            metres_per_unit=metres_per_unit(options.units),
            license=LICENSE,
            attribution=ATTRIBUTION,
            files=[str(f) for f in files],
            changes=changes,
        )


ADAPTER = TwoByTwoAdapter()
