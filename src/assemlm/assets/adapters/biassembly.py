"""BiAssembly (Shen et al., ICML 2025): two-piece fractured objects for bimanual assembly.

ASSUMED layout (from the authors' public code, ``data_generation/collect_single.py``, which
reads ``<obj_dir>/<category>/<shape_id>/<cut_type>/piece_{0,1}.urdf`` from their
pre-processed Breaking Bad "everyday2pieces" subset; tested on fixtures only, not on the
released files)::

    <category>/<shape_id>/<cut>/piece_0.obj, piece_1.obj   (+ piece_*.urdf, ignored)

Each cut folder (any name, e.g. ``fractured_3``) is one object with id
``<category>_<shape_id>_<cut>``; its two ``piece_<j>`` meshes are the parts, named from the
files, already assembled (a cut folder without exactly two pieces is rejected). Category: the
category folder; macro ``fragment``. Frame and unit as Breaking Bad, its base (``up`` option,
default ``y``; unit unknown).

Official split: ``split_file`` (relative to the root), the authors' ``data_classify.json``
form ``{category: {shape_id: label}}``; ``split_labels`` maps a label to a split (default
Train -> train, Test1 and Test2 -> test); other labels (e.g. Dessert) and unlisted shapes get
the hash split.
"""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import Field

from assemlm.assets.adapters._layouts import SourceOptions, no_objects, require_dir, select_categories, unique_refs
from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, OfficialSplit, RawObject
from assemlm.assets.adapters.breaking_bad import find_cuts, load_fragments
from assemlm.geometry.frames import UpAxis

LICENSE = "BiAssembly data terms (pre-processed Breaking Bad; see sites.google.com/view/biassembly)"
ATTRIBUTION = (
    "Yan Shen, Ruihai Wu, Yubin Ke, Xinyuan Song, Zeyi Li, Xiaoqi Li, Hongwei Fan, Haoran Lu, Hao Dong "
    "(BiAssembly, ICML 2025); Breaking Bad (Sellán et al., NeurIPS 2022 D&B)"
)
LAYOUT = "<category>/<shape_id>/<cut>/piece_0.obj, piece_1.obj"
PIECES = 2


class Options(SourceOptions):
    up: UpAxis = "y"
    categories: list[str] = Field(default=[], description="Categories to ingest; [] for all.")
    split_file: str | None = Field(default=None, description="data_classify.json, relative to the root.")
    split_labels: dict[str, OfficialSplit] = Field(default={"Train": "train", "Test1": "test", "Test2": "test"})


def read_split_file(path: Path, labels: dict[str, OfficialSplit]) -> dict[tuple[str, str], OfficialSplit]:
    """``(category, shape_id) -> split`` from a ``data_classify.json``; errors name the file."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AdapterError(f"{path}: split file not found (option split_file)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise AdapterError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise AdapterError(f"{path}: expected {{category: {{shape_id: label}}}}")
    return {
        (category, str(shape)): labels[label]
        for category, shapes in data.items()
        for shape, label in shapes.items()
        if label in labels
    }


class BiAssemblyAdapter(Adapter):
    name = "biassembly"
    Options = Options

    def discover(self, root: Path, options: Options, seed: int) -> list[ObjectRef]:
        root = require_dir(root, self.name)
        splits = read_split_file(root / options.split_file, options.split_labels) if options.split_file else {}
        refs = [
            ObjectRef(c.object_id, c.category, c.path, key=splits.get((c.category, c.obj)))
            for c in find_cuts(root, lambda name: name, flat=False)
        ]
        refs = select_categories(refs, options.categories)
        if not refs:
            raise no_objects(root, self.name, LAYOUT)
        return unique_refs(refs, root)

    def load(self, ref: ObjectRef, options: Options) -> RawObject:
        return load_fragments(ref, options.up, options.units, LICENSE, ATTRIBUTION, pieces=PIECES)


ADAPTER = BiAssemblyAdapter()
