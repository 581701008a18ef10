"""A small wheel-like zip in FurnitureBench's layout, for the ``furniture_bench`` adapter.

Two furniture, in metres, base part -y up like FurnitureBench's models:

- ``bench_table``: a top (12 x 2 x 8 cm box) and two identical legs (2 x 6 x 2 cm) sharing one
  slot list; only ``leg1`` has a ``default_assembled_pose`` (it picks slot 1, so ``leg2`` takes
  slot 0). Its URDFs use the wheel's ``../mesh`` quirk (resolved one folder up).
- ``totem``: a chain: base plate, a bar attached to the base rotated -90 degrees about z, a cap
  attached to the bar (pair (1, 2)), so the cap lands right only if poses compose as
  ``pose_bar @ slot``.

Plus ``furniture.py`` (the base class) and ``one_piece.py`` (a subclass with no poses of its
own, like ``one_leg``): neither is an object.
"""

from __future__ import annotations

import hashlib
import zipfile
from pathlib import Path

import numpy as np
import trimesh

WHEEL = "furniture_bench-0.1-py3-none-any.whl"

#: Box extents (metres) of every part's mesh, centred on its own origin.
EXTENTS = {
    "bench_table_top": (0.12, 0.02, 0.08),
    "bench_table_leg1": (0.02, 0.06, 0.02),
    "bench_table_leg2": (0.02, 0.06, 0.02),
    "totem_base": (0.06, 0.02, 0.06),
    "totem_bar": (0.04, 0.02, 0.02),
    "totem_cap": (0.02, 0.03, 0.05),
}

BENCH_TABLE = """
import numpy as np

from furniture_bench.utils.pose import get_mat
from furniture_bench.furniture.furniture import Furniture
from furniture_bench.config import config


class BenchTable(Furniture):
    def __init__(self):
        super().__init__()
        furniture_conf = config["furniture"]["bench_table"]
        self.parts = [
            Top(furniture_conf["top"], 0),
            Leg(furniture_conf["leg1"], 1),
            Leg(furniture_conf["leg2"], 2),
        ]
        self.assembled_rel_poses[(0, 1)] = [
            get_mat([-0.04, 0.04, 0.0], [0, 0, 0]),
            get_mat([0.04, 0.04, 0.0], [0, np.pi / 2, 0]),
        ]
        self.assembled_rel_poses[(0, 2)] = self.assembled_rel_poses[(0, 1)]
        self.should_be_assembled = [(0, 2), (0, 1)]
"""

TOTEM = """
import numpy as np

from furniture_bench.utils.pose import get_mat
from furniture_bench.furniture.furniture import Furniture
from furniture_bench.config import config


class Totem(Furniture):
    def __init__(self):
        super().__init__()
        furniture_conf = config["furniture"]["totem"]
        self.parts = [
            Base(furniture_conf["base"], 0),
            Bar(furniture_conf["bar"], 1),
            Cap(furniture_conf["cap"], 2),
        ]
        self.assembled_rel_poses = {}
        self.assembled_rel_poses[(0, 1)] = [get_mat([0, -0.03, 0], [0, 0, -np.pi / 2])]
        self.assembled_rel_poses[(1, 2)] = [get_mat([0, 0, 0], [0, 0, 0]) @ get_mat([0.03, 0, 0], [0, 0, 0])]
        self.should_be_assembled = [(0, 1), (1, 2)]
"""

ONE_PIECE = """
from furniture_bench.furniture.totem import Totem


class OnePiece(Totem):
    def __init__(self):
        super().__init__()
        self.should_be_assembled = [(0, 1)]
"""

FURNITURE_BASE = """
class Furniture:
    def __init__(self):
        self.parts = []
        self.assembled_rel_poses = {}
        self.should_be_assembled = []
"""

CONFIG = """
import numpy as np
from typing import Any, Dict

from furniture_bench.utils.pose import get_mat, rot_mat

config: Dict[str, Any] = {
    "robot": {"hz": 10},
    "furniture": {
        "bench_table": {
            "tag_size": 0.0195,
            "top": {"name": "bench_table_top", "asset_file": "furniture/urdf/bench_table/bench_table_top.urdf",
                    "reset_ori": [rot_mat(np.array([-np.pi / 2, 0, np.pi]), hom=True)]},
            "leg1": {"name": "bench_table_leg1", "asset_file": "furniture/urdf/bench_table/bench_table_leg1.urdf",
                     "default_assembled_pose": get_mat(np.array([0.04, 0.04, 0.001]), [0, np.pi / 2, 0])},
            "leg2": {"name": "bench_table_leg2", "asset_file": "furniture/urdf/bench_table/bench_table_leg2.urdf"},
        },
        "totem": {
            "base": {"name": "totem_base", "asset_file": "furniture/urdf/totem/totem_base.urdf"},
            "bar": {"name": "totem_bar", "asset_file": "furniture/urdf/totem/totem_bar.urdf"},
            "cap": {"name": "totem_cap", "asset_file": "furniture/urdf/totem/totem_cap.urdf"},
        },
    },
}
"""

URDF = """<?xml version="1.0"?>
<robot name="{name}">
    <link name="{name}">
        <visual>
            <geometry>
                <mesh filename="{filename}" scale="1 1 1"/>
            </geometry>
        </visual>
    </link>
</robot>
"""


def obj_text(extents: tuple[float, float, float]) -> str:
    """An OBJ of a box with the given extents (metres) centred on the origin."""
    return trimesh.exchange.obj.export_obj(trimesh.creation.box(extents=extents), include_normals=False)


def members(modules: dict[str, str] | None = None) -> dict[str, str]:
    """Every member of the fixture wheel, name -> text; ``modules`` replaces or adds furniture
    modules (``name`` -> source) for tests of broken inputs."""
    out = {
        "furniture_bench-0.1.dist-info/METADATA": (
            "Metadata-Version: 2.1\nName: furniture-bench\nVersion: 0.1\n\nFixture.\n"
        ),
        "furniture_bench-0.1.dist-info/LICENSE": "MIT License\n\nCopyright (c) 2023 fixture\n",
        "furniture_bench/__init__.py": "",
        "furniture_bench/config.py": CONFIG,
        "furniture_bench/furniture/__init__.py": "",
        "furniture_bench/furniture/furniture.py": FURNITURE_BASE,
        "furniture_bench/furniture/bench_table.py": BENCH_TABLE,
        "furniture_bench/furniture/totem.py": TOTEM,
        "furniture_bench/furniture/one_piece.py": ONE_PIECE,
    }
    for name, extents in EXTENTS.items():
        furniture = name.rsplit("_", 1)[0]
        # bench_table's URDFs say ../mesh (one level short), like the real wheel's square_table.
        up = "../" if furniture == "bench_table" else "../../"
        out[f"furniture_bench/assets/furniture/urdf/{furniture}/{name}.urdf"] = URDF.format(
            name=name, filename=f"{up}mesh/{furniture}/{name}.obj"
        )
        out[f"furniture_bench/assets/furniture/mesh/{furniture}/{name}.obj"] = obj_text(extents)
    for name, source in (modules or {}).items():
        out[f"furniture_bench/furniture/{name}.py"] = source
    return out


def write_wheel(root: Path, modules: dict[str, str] | None = None) -> str:
    """Write the fixture wheel into ``root``; returns its sha256 (bytes are deterministic)."""
    root.mkdir(parents=True, exist_ok=True)
    path = root / WHEEL
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, text in sorted(members(modules).items()):
            zf.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), text)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def build(root: Path) -> dict:
    sha256 = write_wheel(root)
    return {"options": {"sha256": sha256, "download": False}, "objects": 2}


def expected_bounds() -> dict[str, np.ndarray]:
    """(2, 3) bounds of every part in the adapter's output frame (metres; base part at the
    origin, then turned upright by -90 degrees about x: (x, y, z) -> (x, z, -y))."""

    def box(centre, extents):
        c, e = np.asarray(centre, float), np.asarray(extents, float) / 2
        return np.stack([c - e, c + e])

    def upright(bounds):
        corners = np.array([[x, y, z] for x in bounds[:, 0] for y in bounds[:, 1] for z in bounds[:, 2]])
        moved = corners @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float).T
        return np.stack([moved.min(axis=0), moved.max(axis=0)])

    source_frame = {
        "bench_table_top": box([0, 0, 0], EXTENTS["bench_table_top"]),
        # leg1 takes slot 1 (its default pose): rotated about y, a 2 x 6 x 2 box keeps its extents
        "bench_table_leg1": box([0.04, 0.04, 0], EXTENTS["bench_table_leg1"]),
        "bench_table_leg2": box([-0.04, 0.04, 0], EXTENTS["bench_table_leg2"]),
        "totem_base": box([0, 0, 0], EXTENTS["totem_base"]),
        # the bar rotated -90 degrees about z: its x extent along y
        "totem_bar": box([0, -0.03, 0], (0.02, 0.04, 0.02)),
        # the cap at bar @ (0.03, 0, 0): 3 cm further along the bar's x, i.e. world -y
        "totem_cap": box([0, -0.06, 0], (0.03, 0.02, 0.05)),
    }
    return {name: upright(b) for name, b in source_frame.items()}
