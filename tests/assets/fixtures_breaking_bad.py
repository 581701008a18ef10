"""Fixture in the decompressed Breaking Bad subset layout (3 objects, y-up)::

    Bowl/abc123/fractured_0/piece_0.obj, piece_1.obj, piece_2.obj
    Bowl/abc123/mode_1/piece_0.obj, piece_1.obj
    Mug/1/fractured_3/piece_0.obj, piece_1.obj

Pieces are slabs of one box cut along x, tallest along y.
"""

from __future__ import annotations

from pathlib import Path

import trimesh

from tests.assets.fixtures_folder import box, write_parts


def slabs(count: int, width: float = 0.3, height: float = 0.6, depth: float = 0.2) -> list[trimesh.Trimesh]:
    """``count`` touching slabs side by side along x forming one ``width`` x ``height`` x
    ``depth`` box (y is the tall axis)."""
    step = width / count
    return [box((step, height, depth), (-width / 2 + step * (i + 0.5), height / 2, 0.0)) for i in range(count)]


def write_fracture(folder: Path, count: int) -> None:
    write_parts(folder, [f"piece_{j}.obj" for j in range(count)], slabs(count))


def build(root: Path) -> dict:
    write_fracture(root / "Bowl" / "abc123" / "fractured_0", 3)
    write_fracture(root / "Bowl" / "abc123" / "mode_1", 2)
    write_fracture(root / "Mug" / "1" / "fractured_3", 2)
    return {"options": {}, "objects": 3}
