"""Fixture in the PartNet ``data_v0`` layout (2 objects, y-up)::

    1001/{meta.json (Chair), result.json, objs/original-1.obj, original-2.obj, new-0.obj}
    2002/{meta.json (Mug), result.json, objs/original-1.obj, original-3.obj}

Chair hierarchy: chair -> {chair_base -> {leg (original-1), leg (original-2)}, chair_seat
(new-0)}: 2 parts at level 1, 3 at level 2.
"""

from __future__ import annotations

import json
from pathlib import Path

from tests.assets.fixtures_folder import box, write_mesh


def node(node_id: int, name: str, objs: list[str] | None = None, children: list[dict] | None = None) -> dict:
    out: dict = {"id": node_id, "name": name, "text": name.replace("_", " ").title()}
    if objs is not None:
        out["objs"] = objs
    if children is not None:
        out["children"] = children
    return out


CHAIR = [
    node(
        0,
        "chair",
        children=[
            node(1, "chair_base", children=[node(3, "leg", ["original-1"]), node(4, "leg", ["original-2"])]),
            node(2, "chair_seat", ["new-0"]),
        ],
    )
]
MUG = [node(0, "mug", children=[node(1, "body", ["original-1"]), node(2, "handle", ["original-3"])])]


def write_object(root: Path, anno_id: str, category: str, result: list, objs: dict) -> None:
    folder = root / anno_id
    for name, mesh in objs.items():
        write_mesh(folder / "objs" / f"{name}.obj", mesh)
    (folder / "result.json").write_text(json.dumps(result))
    (folder / "meta.json").write_text(json.dumps({"model_cat": category, "anno_id": anno_id, "model_id": "x"}))


def build(root: Path) -> dict:
    write_object(
        root,
        "1001",
        "Chair",
        CHAIR,
        {
            "original-1": box((0.05, 0.4, 0.05), (-0.2, 0.2, 0.0)),
            "original-2": box((0.05, 0.4, 0.05), (0.2, 0.2, 0.0)),
            "new-0": box((0.5, 0.05, 0.4), (0.0, 0.425, 0.0)),
        },
    )
    write_object(
        root,
        "2002",
        "Mug",
        MUG,
        {
            "original-1": box((0.1, 0.12, 0.1), (0.0, 0.06, 0.0)),
            "original-3": box((0.04, 0.08, 0.02), (0.07, 0.06, 0.0)),
        },
    )
    return {"options": {}, "objects": 2}
