"""Fixture in the ``folder`` adapter's layout, plus the small geometry writers every
file-adapter fixture uses (boxes stacked along an up axis, written in any mesh format).

Tree (4 objects)::

    stool/leg.obj, seat.ply                 flat, no object.yaml (z-up, unit unknown)
    furniture/shelf/{a_side.stl, b_board.off, object.yaml}   nested; cm, y-up, order, names
    lamp.zip  ->  lamp/{base.obj, pole.obj, object.yaml}      an archived object folder
    vase/{body.glb, neck.glb}               glTF parts: up 'auto' -> y
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

import numpy as np
import trimesh

AXES = {"x": 0, "y": 1, "z": 2}


def box(extents: tuple[float, float, float], centre: tuple[float, float, float]) -> trimesh.Trimesh:
    """An axis-aligned box with ``extents`` (3,) centred at ``centre`` (3,), source units."""
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    return mesh


def tower(sizes: list[tuple[float, float, float]], up: str = "z") -> list[trimesh.Trimesh]:
    """Boxes of ``sizes`` (extents along x, y, z) stacked along ``up``, each touching the next,
    the first resting at 0 and all centred on the other two axes."""
    axis = AXES[up]
    meshes, level = [], 0.0
    for size in sizes:
        centre = np.zeros(3)
        centre[axis] = level + size[axis] / 2
        meshes.append(box(size, tuple(centre)))
        level += size[axis]
    return meshes


def write_mesh(path: Path, mesh: trimesh.Trimesh) -> Path:
    """Write ``mesh`` in the format of ``path``'s suffix (obj, ply, stl, off, glb)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data = mesh.export(file_type=path.suffix[1:])
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def write_parts(folder: Path, names: list[str], meshes: list[trimesh.Trimesh]) -> list[Path]:
    """One file per part (``names`` carry the suffixes) in ``folder``."""
    return [write_mesh(folder / name, mesh) for name, mesh in zip(names, meshes, strict=True)]


def ingest_source(adapter: str, root: Path, out: Path, workers: int | None = None, **options):
    """Ingest one source (no procedural objects; ``workers`` processes, default the params');
    returns the report and ``{id: (record, meshes)}`` of the store."""
    from assemlm.assets.ingest import ingest
    from assemlm.assets.store import iter_object_dirs, read_object
    from assemlm.config import PROJECT_ROOT, load_params

    overrides = {
        "assets.procedural.categories": [],
        "assets.sources": [{"adapter": adapter, "path": str(root), "options": options}],
    }
    if workers is not None:
        overrides["assets.workers"] = workers
    report = ingest(
        load_params(PROJECT_ROOT / "params.yaml", overrides=overrides), out, progress=False, workdir=root.parent
    )
    stored = {}
    for obj_dir in iter_object_dirs(out):
        record, meshes = read_object(obj_dir)
        stored[record.id] = (record, meshes)
    return report, stored


def zip_folder(folder: Path, archive: Path, inside: str) -> Path:
    """Zip every file of ``folder`` under the folder name ``inside`` (sorted, fixed times)."""
    with zipfile.ZipFile(archive, "w") as zf:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                info = zipfile.ZipInfo(f"{inside}/{path.relative_to(folder).as_posix()}", (2020, 1, 1, 0, 0, 0))
                zf.writestr(info, path.read_bytes())
    return archive


SHELF_YAML = """\
category: shelf
macro_category: furniture
units: cm
up: y
order: [b_board.off, 0]
part_names: {a_side.stl: side panel}
license: CC0-1.0
attribution: fixture
"""


def build(root: Path) -> dict:
    write_parts(root / "stool", ["leg.obj", "seat.ply"], tower([(0.1, 0.1, 0.4), (0.3, 0.3, 0.05)]))
    shelf = root / "furniture" / "shelf"
    write_parts(shelf, ["a_side.stl", "b_board.off"], tower([(40, 2, 30), (40, 60, 30)], up="y"))
    (shelf / "object.yaml").write_text(SHELF_YAML)
    with tempfile.TemporaryDirectory() as staging:
        write_parts(Path(staging), ["base.obj", "pole.obj"], tower([(0.2, 0.2, 0.02), (0.02, 0.02, 0.5)]))
        (Path(staging) / "object.yaml").write_text("category: lamp\nunits: m\n")
        zip_folder(Path(staging), root / "lamp.zip", "lamp")
    write_parts(root / "vase", ["body.glb", "neck.glb"], tower([(0.2, 0.3, 0.2), (0.1, 0.2, 0.1)], up="y"))
    return {"options": {}, "objects": 4}
