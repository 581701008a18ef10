"""Fixture in the assumed BiAssembly layout (2 objects, y-up) with its split file::

Mug/5b0c679e/fractured_0/piece_0.obj, piece_1.obj, piece_0.urdf, piece_1.urdf
Vase/1/mode_2/piece_0.obj, piece_1.obj
data_classify.json: {"Mug": {"5b0c679e": "Test1"}, "Vase": {"1": "Train"}}
"""

from __future__ import annotations

import json
from pathlib import Path

from tests.assets.fixtures_breaking_bad import write_fracture

SPLITS = {"Mug": {"5b0c679e": "Test1"}, "Vase": {"1": "Train"}}


def build(root: Path) -> dict:
    mug = root / "Mug" / "5b0c679e" / "fractured_0"
    write_fracture(mug, 2)
    for j in range(2):
        (mug / f"piece_{j}.urdf").write_text(f"<robot name='piece_{j}'/>\n")
    write_fracture(root / "Vase" / "1" / "mode_2", 2)
    (root / "data_classify.json").write_text(json.dumps(SPLITS))
    return {"options": {"split_file": "data_classify.json"}, "objects": 2}
