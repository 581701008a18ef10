"""Fixture in the IKEA-Manuals-at-Work ``data/parts/`` layout, both forms (2 objects)::

    bench_fixture/00.obj, 01.obj          flattened (as the shared sample): id bench_fixture
    Table/lack_fixture/00.obj .. 02.obj   published: id table_lack_fixture

Parts are y-up boxes, tallest along y, assembled.
"""

from __future__ import annotations

from pathlib import Path

from tests.assets.fixtures_folder import tower, write_parts


def build(root: Path) -> dict:
    write_parts(root / "bench_fixture", ["00.obj", "01.obj"], tower([(1.2, 0.4, 0.3), (1.2, 0.05, 0.4)], up="y"))
    write_parts(
        root / "Table" / "lack_fixture",
        ["00.obj", "01.obj", "02.obj"],
        tower([(0.05, 0.4, 0.05), (0.5, 0.05, 0.5), (0.05, 0.4, 0.05)], up="y"),
    )
    return {"options": {}, "objects": 2}
