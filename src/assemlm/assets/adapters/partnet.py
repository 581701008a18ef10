"""PartNet (Mo et al., CVPR 2019), the ``data_v0`` layout::

    <anno_id>/result.json     the part hierarchy: a list holding the root node; each node has
                              ``id``, ``name``, ``text``, optional ``objs`` (mesh names) and
                              optional ``children``
    <anno_id>/objs/<name>.obj the leaf meshes, all in the assembled configuration
    <anno_id>/meta.json       ``model_cat`` (the category), ``anno_id``, ``model_id``, ...

Parts are the nodes ``level`` levels below the root (default 1: the root's children); a branch
that ends above that level is one part itself. Each part is the union of every obj named in
its subtree (the node's own ``objs`` and its descendants', each once), named by the node's
``name``. An obj claimed by two parts, or a part with no objs, is an error naming
``result.json``. Object id: ``<anno_id>``; category: ``meta.json`` ``model_cat``; macro category
from ``macro_map`` (default furniture for Bed, Chair, StorageFurniture and Table) or
``default_macro``. PartNet meshes are y-up (ShapeNet frame); unit unknown.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import Field

from assemlm.assets.adapters._layouts import (
    SourceOptions,
    load_part,
    metres_per_unit,
    no_objects,
    require_dir,
    safe_id,
    subfolders,
    union,
    unique_refs,
)
from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, Part, RawObject
from assemlm.assets.store import MacroCategory
from assemlm.geometry.frames import UpAxis

RESULT_JSON = "result.json"
META_JSON = "meta.json"
OBJS_DIR = "objs"
FURNITURE = ("Bed", "Chair", "StorageFurniture", "Table")
LICENSE = "PartNet / ShapeNet terms of use (non-commercial research and education)"
ATTRIBUTION = (
    "Kaichun Mo, Shilin Zhu, Angel X. Chang, Li Yi, Subarna Tripathi, Leonidas J. Guibas, Hao Su (PartNet, CVPR 2019)"
)
UNKNOWN_CATEGORY = "unknown"
LAYOUT = "<anno_id>/{result.json, meta.json, objs/*.obj}"


class Options(SourceOptions):
    level: int = Field(default=1, ge=1, description="Hierarchy level of the parts (1: the root's children).")
    macro_map: dict[str, MacroCategory] = Field(default={c: "furniture" for c in FURNITURE})
    default_macro: MacroCategory = "daily"
    categories: list[str] = Field(default=[], description="model_cat values to ingest; [] for all.")
    up: UpAxis = "y"


def read_json(path: Path) -> Any:
    """The JSON in ``path``; errors name the file."""
    if not path.is_file():
        raise AdapterError(f"{path}: no such file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise AdapterError(f"{path}: not valid JSON ({exc})") from None


def model_category(folder: Path) -> str:
    """``model_cat`` of the object's ``meta.json``."""
    path = folder / META_JSON
    meta = read_json(path)
    category = meta.get("model_cat") if isinstance(meta, dict) else None
    if not isinstance(category, str) or not category:
        raise AdapterError(f"{path}: no 'model_cat' string")
    return category


def root_node(result: Any, path: Path) -> dict:
    """The single root node of a ``result.json`` (a one-element list or the node itself)."""
    nodes = result if isinstance(result, list) else [result]
    if len(nodes) != 1 or not isinstance(nodes[0], dict):
        raise AdapterError(f"{path}: expected one root node, got {len(nodes)}")
    return nodes[0]


def subtree_objs(node: dict, path: Path) -> list[str]:
    """Every obj name in ``node``'s subtree, each once, in pre-order."""
    found: dict[str, None] = {}
    stack = [node]
    while stack:
        current = stack.pop()
        objs, children = current.get("objs", []), current.get("children", [])
        if not isinstance(objs, list) or not isinstance(children, list):
            raise AdapterError(f"{path}: node {current.get('id')!r}: 'objs' and 'children' must be lists")
        found.update(dict.fromkeys(str(o) for o in objs))
        stack += reversed(children)
    return list(found)


def nodes_at_level(root: dict, level: int) -> list[dict]:
    """The nodes ``level`` levels below ``root``; a branch ending earlier gives its last node."""
    nodes = [root]
    for _ in range(level):
        nodes = [child for n in nodes for child in (n.get("children") or [n])]
    return nodes


def part_objs(root: dict, level: int, path: Path) -> list[tuple[str, list[str]]]:
    """``(name, obj names)`` per part; an obj in two parts or a part without objs is an error."""
    parts, owner = [], {}
    for node in nodes_at_level(root, level):
        name = str(node.get("name") or node.get("text") or f"node_{node.get('id')}")
        objs = subtree_objs(node, path)
        if not objs:
            raise AdapterError(f"{path}: part {name!r} (node {node.get('id')!r}) names no objs")
        for obj in objs:
            if obj in owner:
                raise AdapterError(f"{path}: obj {obj!r} belongs to two parts, {owner[obj]!r} and {name!r}")
            owner[obj] = name
        parts.append((name, objs))
    return parts


def object_ref(folder: Path) -> ObjectRef:
    """The ref of one ``<anno_id>`` folder; an unreadable ``meta.json`` is kept as the ref's
    ``key`` (loading it then raises), so it is this object's rejection, not the source's."""
    try:
        return ObjectRef(safe_id(folder.name), model_category(folder), folder)
    except AdapterError as exc:
        return ObjectRef(safe_id(folder.name), UNKNOWN_CATEGORY, folder, key=str(exc))


class PartNetAdapter(Adapter):
    name = "partnet"
    Options = Options

    def discover(self, root: Path, options: Options, seed: int) -> list[ObjectRef]:
        root = require_dir(root, self.name)
        folders = [f for f in subfolders(root) if (f / RESULT_JSON).exists() or (f / META_JSON).exists()]
        if not folders:
            raise no_objects(root, self.name, LAYOUT)
        refs = [object_ref(f) for f in folders]
        wanted = set(options.categories)
        return unique_refs([r for r in refs if r.key is not None or not wanted or r.category in wanted], root)

    def load(self, ref: ObjectRef, options: Options) -> RawObject:
        if ref.key is not None:
            raise AdapterError(ref.key)
        result_path = ref.path / RESULT_JSON
        root = root_node(read_json(result_path), result_path)
        groups = part_objs(root, options.level, result_path)
        files: list[str] = [str(result_path), str(ref.path / META_JSON)]
        parts: list[Part] = []
        for name, objs in groups:
            paths = [ref.path / OBJS_DIR / f"{obj}.obj" for obj in objs]
            parts.append((name, union([load_part(p) for p in paths])))
            files += [str(p) for p in paths]
        n_objs = sum(len(objs) for _, objs in groups)
        return RawObject(
            object_id=ref.object_id,
            category=ref.category,
            macro_category=options.macro_map.get(ref.category, options.default_macro),
            parts=parts,
            up=options.up,
            metres_per_unit=metres_per_unit(options.units),
            license=LICENSE,
            attribution=ATTRIBUTION,
            files=files,
            changes=[f"merged {n_objs} leaf obj files into {len(parts)} parts at hierarchy level {options.level}"]
            if n_objs > len(parts)
            else [],
        )


ADAPTER = PartNetAdapter()
