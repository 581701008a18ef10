"""Reading part meshes from source files: one function, clear errors naming the file.

Formats: OBJ, PLY, STL, OFF, GLB and glTF. A file holding a scene (several geometries, glTF
node transforms) is flattened into one mesh with the scene graph applied. Vertices and faces
are kept as the file has them (``process=False``): repairs happen in validation, recorded.
A file larger than ``MAX_MESH_BYTES`` is refused unread: trimesh parses a whole file in
memory, and OBJ text costs about 15 times its size while parsed (a 200 MB OBJ of vertex
lines peaked at 3.2 GB), so one oversized part could exhaust an ingest worker.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
#: Largest part mesh file read (bytes): 128 MiB, over 30 times the largest real part file in
#: the shared data (3.8 MB), and about 2 GB of parser memory at most for OBJ text.
MAX_MESH_BYTES = 128 * 2**20


class MeshReadError(ValueError):
    """A mesh file that cannot be read; the message names the file and the problem."""


def is_mesh_file(path: Path) -> bool:
    return path.suffix.lower() in MESH_SUFFIXES


def load_mesh(path: Path) -> trimesh.Trimesh:
    """The triangle mesh in ``path`` (source units and frame). Raises :class:`MeshReadError`
    for an unknown format, an unreadable file, or a file with no triangles."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshReadError(f"{path}: unknown mesh format {suffix!r}; allowed: {', '.join(MESH_SUFFIXES)}")
    if not path.is_file():
        raise MeshReadError(f"{path}: no such file")
    size = path.stat().st_size
    if size == 0:
        raise MeshReadError(f"{path}: empty file (0 bytes)")
    if size > MAX_MESH_BYTES:
        raise MeshReadError(
            f"{path}: {size} bytes, more than the limit of {MAX_MESH_BYTES} bytes for one part mesh "
            "(assemlm.assets.meshio.MAX_MESH_BYTES)"
        )
    try:
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as exc:  # trimesh raises many kinds for a broken file
        raise MeshReadError(f"{path}: unreadable {suffix[1:].upper()} file ({type(exc).__name__}: {exc})") from None
    mesh = _as_mesh(loaded, path)
    if len(mesh.faces) == 0:
        raise MeshReadError(f"{path}: no triangles in the file")
    return mesh


def _as_mesh(loaded: object, path: Path) -> trimesh.Trimesh:
    if isinstance(loaded, trimesh.Trimesh):
        return loaded
    if isinstance(loaded, trimesh.Scene):
        geometry = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geometry:
            raise MeshReadError(
                f"{path}: the scene holds no triangle meshes (empty, truncated or not a {path.suffix[1:].upper()} file)"
            )
        return trimesh.util.concatenate(geometry) if len(geometry) > 1 else geometry[0]
    raise MeshReadError(f"{path}: holds {type(loaded).__name__}, not a triangle mesh")


def mesh_from_arrays(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A mesh from ``(V, 3)`` vertices and ``(F, 3)`` faces, as given (no processing)."""
    return trimesh.Trimesh(vertices=np.asarray(vertices, np.float64), faces=np.asarray(faces, np.int64), process=False)
