"""Hunyuan3D-like inputs for the ``hunyuan3d`` adapter: GLBs written by trimesh as Hunyuan3D
emits them (glTF y-up, normalized into a unit box around the origin, vertices split at every
face like texture seams, a textured material), each part with floating fragments (small
detached spheres) and a hole (the faces around one vertex of a flat face removed), plus a
``manifest.yaml`` per task.

Tasks (sizes in cm, z-up object frame):

- ``blocks``: a 6 x 4 x 2 base and a 3 x 2 x 1.5 block on it, turned 90 degrees about z
  (rpy), measured as three extents each;
- ``peg_board``: a 5 x 5 x 1 plate and a 3 cm tall peg (radius 0.5) standing on it, turned 30
  degrees about z (quaternion), the peg measured by its longest side only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
import yaml
from PIL import Image

from assemlm.geometry.frames import Y_UP_TO_Z_UP


@dataclass(frozen=True)
class FixturePart:
    """A part as made: its body (z-up, cm, centred), floaters (centre cm, radius cm) and the
    point whose nearest vertex loses its faces (the hole); ``None``: no hole."""

    name: str
    body: trimesh.Trimesh
    floaters: tuple[tuple[tuple[float, float, float], float], ...]
    hole_at: tuple[float, float, float] | None
    colour: tuple[int, int, int] = (200, 120, 40)


@dataclass
class FixtureTask:
    name: str
    manifest: dict
    parts: list[FixturePart] = field(default_factory=list)


def subdivided_box(extents: tuple[float, float, float], times: int = 2) -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=extents)
    vertices, faces = mesh.vertices, mesh.faces
    for _ in range(times):
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return trimesh.Trimesh(vertices, faces, process=False)


def punch_hole(mesh: trimesh.Trimesh, near: tuple[float, float, float]) -> tuple[trimesh.Trimesh, int]:
    """The mesh without the faces around the vertex nearest ``near``; and how many went."""
    vertex = int(np.argmin(np.linalg.norm(mesh.vertices - np.asarray(near), axis=1)))
    around = (mesh.faces == vertex).any(axis=1)
    return trimesh.Trimesh(mesh.vertices, mesh.faces[~around], process=False), int(around.sum())


def hunyuan_like(part: FixturePart) -> trimesh.Trimesh:
    """The part as Hunyuan3D would emit it (see the module docstring)."""
    body = part.body
    if part.hole_at is not None:
        body, _ = punch_hole(body, part.hole_at)
    spheres = [trimesh.creation.icosphere(subdivisions=1, radius=r).apply_translation(c) for c, r in part.floaters]
    mesh = trimesh.util.concatenate([body, *spheres])
    vertices = mesh.vertices @ Y_UP_TO_Z_UP  # z-up -> y-up (the inverse of Y_UP_TO_Z_UP)
    vertices = (vertices - mesh.bounds.mean(axis=0) @ Y_UP_TO_Z_UP) / mesh.extents.max()
    split = vertices[mesh.faces.reshape(-1)]
    seams = trimesh.Trimesh(split, np.arange(len(split)).reshape(-1, 3), process=False)
    uv = (split[:, [0, 2]] - split[:, [0, 2]].min(axis=0)) / np.ptp(split[:, [0, 2]], axis=0)
    image = Image.new("RGB", (4, 4), part.colour)
    seams.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    return seams


def tasks() -> list[FixtureTask]:
    blocks = FixtureTask(
        "blocks",
        {
            "category": "blocks",
            "macro_category": "daily",
            "license": "CC0-1.0",
            "parts": [
                {"file": "base.glb", "name": "base", "size_cm": [6.0, 4.0, 2.0], "pose": {"position_cm": [0, 0, 1.0]}},
                {
                    "file": "top.glb",
                    "name": "top",
                    "size_cm": [3.0, 2.0, 1.5],
                    "pose": {"position_cm": [0.5, 0, 2.75], "rpy_deg": [0, 0, 90]},
                },
            ],
        },
        [
            FixturePart(
                "base",
                subdivided_box((6, 4, 2)),
                (((3.8, 0, 0), 0.15), ((-3.6, 1, 0.5), 0.15), ((0, 2.7, 0), 0.1)),
                (0, 0, 1),
            ),
            FixturePart("top", subdivided_box((3, 2, 1.5)), (((0, 0, 1.4), 0.08),), (1.5, 0, 0), (40, 90, 200)),
        ],
    )
    half_turn = np.radians(30) / 2  # quaternion of 30 degrees about z
    peg_board = FixtureTask(
        "peg_board",
        {
            "category": "peg_board",
            "macro_category": "daily",
            "order": [0, 1],
            "parts": [
                {
                    "file": "parts/plate.glb",
                    "name": "plate",
                    "size_cm": [5.0, 5.0, 1.0],
                    "pose": {"position_cm": [0, 0, 0.5]},
                },
                {
                    "file": "parts/peg.glb",
                    "name": "peg",
                    "size_cm": 3.0,
                    "pose": {
                        "position_cm": [1.0, 1.0, 2.5],
                        "quaternion_wxyz": [float(np.cos(half_turn)), 0.0, 0.0, float(np.sin(half_turn))],
                    },
                },
            ],
        },
        [
            FixturePart("plate", subdivided_box((5, 5, 1)), (((0, 0, 2.0), 0.2), ((3.5, 3.5, 0), 0.1)), (0, 0, -0.5)),
            FixturePart(
                "peg",
                trimesh.creation.cylinder(radius=0.5, height=3.0, sections=16),
                (((0, 0, 2.3), 0.05), ((0.9, 0, -1.0), 0.05)),
                None,
                (30, 160, 60),
            ),
        ],
    )
    return [blocks, peg_board]


def write_task(root: Path, task: FixtureTask, manifest: dict | None = None) -> Path:
    """Write ``<root>/<task>/`` (manifest and GLBs); returns the manifest path."""
    folder = root / task.name
    for spec, part in zip(task.manifest["parts"], task.parts):
        path = folder / spec["file"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(hunyuan_like(part).export(file_type="glb"))
    manifest_path = folder / "manifest.yaml"
    manifest_path.write_text(yaml.safe_dump(manifest if manifest is not None else task.manifest, sort_keys=False))
    return manifest_path


def build(root: Path) -> dict:
    for task in tasks():
        write_task(root, task)
    return {"options": {}, "objects": 2}
