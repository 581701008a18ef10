"""Convex decompositions of part meshes for pybullet's dynamic bodies, cached by content.

A dynamic pybullet body must be convex (or a compound of convex pieces). Each connected
component of a part whose volume fills at least ``convex_ratio`` of its convex hull, or that
is an open surface (no volume to decompose), is taken as its hull; any other is split by
CoACD (Wei et al. 2022: pieces that follow the surface, but minutes on some real CAD parts)
or V-HACD (``vhacdx``: voxel-based, seconds). ``auto``, the default, cuts an axis-layered
solid exactly into prisms (:mod:`assemlm.sim.prisms`) and picks between the two by size
otherwise (:func:`decomposer`). The hulls are written as one Wavefront OBJ
with an ``o`` group per hull, which pybullet loads as a compound of convex hulls. The cache
lives under ``data/sim/convex/``: a file's name is the sha256 of the mesh's vertices and
faces, of the decomposition settings and of :data:`ALGORITHM_VERSION`, so an unchanged part
is never decomposed twice and a changed one (or changed settings) never reads a stale file.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import QhullError

from assemlm.config import DecompositionConfig
from assemlm.fileio import temporary_sibling
from assemlm.sim.prisms import layered_prisms

CACHE_DIR = "data/sim/convex"
#: Part of every cache key: bump it when :func:`split_convex` changes what it returns.
ALGORITHM_VERSION = 5


@dataclass(frozen=True)
class Decomposition:
    """A part's hulls: ``hulls[k]`` is a (V_k, 3) float64 vertex array in canonical units and
    ``faces[k]`` its (F_k, 3) hull triangles; ``volume`` (canonical units cubed; 0 for a flat
    part) and ``centroid`` (3,) (the body's centre of mass: volume-weighted over the hulls,
    the mean vertex of a flat part)."""

    hulls: tuple[np.ndarray, ...]
    faces: tuple[np.ndarray, ...]
    path: Path  # the cached OBJ
    cached: bool  # read from the cache (no decomposition ran)
    seconds: float  # time spent decomposing (0 when cached)

    @cached_property
    def _mass(self) -> tuple[float, np.ndarray]:
        """Computed once, and only for a part that needs it (a dynamic body, not a static one)."""
        volumes, centroids = (np.array(v) for v in zip(*map(hull_mass_properties, self.hulls, self.faces)))
        solid = volumes > 1e-12
        if not solid.any():
            return 0.0, np.concatenate(self.hulls).mean(axis=0)
        return float(volumes[solid].sum()), (volumes[solid, None] * centroids[solid]).sum(0) / volumes[solid].sum()

    @property
    def volume(self) -> float:
        return self._mass[0]

    @property
    def centroid(self) -> np.ndarray:
        return self._mass[1]


def _hull(vertices: np.ndarray) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(vertices, dtype=np.float64))


def hull_mass_properties(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    """``(volume, centroid (3,))`` of a convex hull given as its vertices (V, 3) and triangles
    (F, 3): a fan of tetrahedra from an inside point (exact for a convex solid whatever the
    triangles' winding, and without rebuilding the hull); ``(0, zeros)`` for a flat one."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return 0.0, np.zeros(3)
    apex = vertices.mean(axis=0)
    triangles = vertices[faces] - apex  # (F, 3, 3)
    volumes = np.abs(np.linalg.det(triangles)) / 6.0
    total = float(volumes.sum())
    if total <= 0.0:
        return 0.0, np.zeros(3)
    centroids = apex + triangles.sum(axis=1) / 4.0
    return total, (volumes[:, None] * centroids).sum(axis=0) / total


def mesh_key(mesh: trimesh.Trimesh, settings: DecompositionConfig) -> str:
    """sha256 of the mesh's vertices (float64) and faces (int64), the settings and
    :data:`ALGORITHM_VERSION`."""
    h = hashlib.sha256(f"assemlm-convex-v{ALGORITHM_VERSION}".encode())
    h.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    h.update(json.dumps(settings.model_dump(), sort_keys=True).encode())
    return h.hexdigest()


def split_convex(mesh: trimesh.Trimesh, settings: DecompositionConfig) -> list[np.ndarray]:
    """The part as convex pieces: each connected component is its hull when it is convex
    enough, else its decomposition."""
    components = mesh.split(only_watertight=False) if len(mesh.faces) else []
    hulls: list[np.ndarray] = []
    for component in components if len(components) > 1 else [mesh]:
        hulls += _component_hulls(component, settings)
    return hulls or [np.asarray(mesh.vertices, dtype=np.float64)]  # a flat part: pybullet hulls it


def _component_hulls(mesh: trimesh.Trimesh, settings: DecompositionConfig) -> list[np.ndarray]:
    try:
        hull = mesh.convex_hull
    except QhullError:
        return []  # flat or degenerate: no volume to collide with
    if not mesh.is_volume or mesh.volume >= settings.convex_ratio * hull.volume:
        # convex, or an open surface (low-poly scans, IKEA-Manual pieces): voxel-based
        # decomposition cannot fill what is not closed, so the hull stands for it
        return [np.asarray(hull.vertices, dtype=np.float64)]
    if settings.method == "auto" and (prisms := layered_prisms(mesh)):
        return solid_hulls(prisms)
    if decomposer(len(mesh.faces), settings) == "coacd":
        import coacd

        coacd.set_log_level("error")
        parts = coacd.run_coacd(
            coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
            threshold=settings.threshold,
            max_convex_hull=settings.max_hulls,
            seed=0,
        )
    else:
        import vhacdx

        parts = vhacdx.compute_vhacd(
            np.asarray(mesh.vertices, dtype=np.float64),
            vtk_faces(mesh.faces),
            maxConvexHulls=settings.max_hulls,
            asyncACD=False,
        )
    return solid_hulls([np.asarray(v, dtype=np.float64) for v, _ in parts]) or [np.asarray(hull.vertices)]


def decomposer(faces: int, settings: DecompositionConfig) -> str:
    """The approximate decomposition a concave component of ``faces`` triangles gets (``auto``:
    where it is not axis-layered): CoACD, whose pieces follow the surface (fracture faces,
    holes), up to ``coacd_max_faces``, and V-HACD above (CoACD takes minutes on real CAD parts
    of 10^4 triangles). Decided by size, not by a time limit, so that a decomposition does not
    depend on the machine's speed."""
    if settings.method != "auto":
        return settings.method
    return "coacd" if faces <= settings.coacd_max_faces else "vhacd"


def vtk_faces(faces: np.ndarray) -> np.ndarray:
    """Triangles (M, 3) in the flat VTK polygon layout ``[3, a, b, c, 3, ...]`` (M * 4,) that
    V-HACD reads: given (M, 3) it reads the index lists as polygons of the wrong sizes and
    returns slivers of the surface, not pieces of the volume."""
    faces = np.asarray(faces)
    return np.column_stack((np.full(len(faces), 3), faces)).ravel().astype(np.uint32)


def solid_hulls(pieces: list[np.ndarray]) -> list[np.ndarray]:
    """The hull vertices of each piece that spans a volume (flat or degenerate pieces, which
    decompositions sometimes return, are dropped)."""
    out = []
    for vertices in pieces:
        if len(vertices) < 4:
            continue
        try:
            hull = _hull(vertices)
        except QhullError:
            continue
        if hull.volume > 1e-12:
            out.append(np.asarray(hull.vertices, dtype=np.float64))
    return out


def obj_text(hulls: list[np.ndarray]) -> str:
    """One OBJ ``o`` group per hull (its convex-hull triangles), vertices at full precision."""
    lines, offset = [], 1
    for k, vertices in enumerate(hulls):
        hull = _hull(vertices)
        lines.append(f"o hull_{k}")
        lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in hull.vertices.tolist()]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in hull.faces.tolist()]
        offset += len(hull.vertices)
    return "\n".join(lines) + "\n"


def read_obj(path: Path) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """``(vertices, faces)`` of each hull of an OBJ written by :func:`obj_text`: (V_k, 3)
    float64 vertex arrays and (F_k, 3) triangles indexing them."""
    groups: list[tuple[list[str], list[str]]] = []
    for line in Path(path).read_text().splitlines():
        kind = line[:2]
        if kind == "o ":
            groups.append(([], []))
        elif kind in ("v ", "f "):
            if not groups:
                raise ValueError(f"{path}: {kind.strip()!r} line before the first 'o' group")
            groups[-1][kind == "f "].append(line[2:])
    if not groups:
        raise ValueError(f"{path}: no hulls")
    hulls, faces, offset = [], [], 0
    for k, (v_lines, f_lines) in enumerate(groups):
        try:
            hulls.append(np.array(" ".join(v_lines).split(), dtype=np.float64).reshape(-1, 3))
            faces.append(np.array(" ".join(f_lines).split(), dtype=np.int64).reshape(-1, 3) - 1 - offset)
        except ValueError as exc:
            raise ValueError(f"{path}: hull {k} is not three numbers per 'v' and 'f' line ({exc})") from None
        offset += len(hulls[-1])
    return tuple(hulls), tuple(faces)


class ConvexCache:
    """Decompositions stored as ``<root>/<key[:2]>/<key>.obj`` (written atomically, so pool
    workers may share one cache; each instance also keeps what it has read, since an
    object's assembled parts come back at every step). ``seconds``: the time it has spent
    decomposing."""

    def __init__(self, root: Path, settings: DecompositionConfig):
        self.root = Path(root)
        self.settings = settings
        self.seconds = 0.0
        self._read: dict[str, Decomposition] = {}

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.obj"

    def get(self, mesh: trimesh.Trimesh) -> Decomposition:
        """The part's decomposition: from the cache, or computed and stored."""
        key = mesh_key(mesh, self.settings)
        if key in self._read:
            return replace(self._read[key], cached=True, seconds=0.0)
        self._read[key] = self._get(key, mesh)
        return self._read[key]

    def _get(self, key: str, mesh: trimesh.Trimesh) -> Decomposition:
        path = self.path(key)
        if path.is_file():
            return Decomposition(*read_obj(path), path, cached=True, seconds=0.0)
        start = time.perf_counter()
        hulls = split_convex(mesh, self.settings)
        seconds = time.perf_counter() - start
        self.seconds += seconds
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_sibling(path)
        tmp.write_text(obj_text(hulls))
        tmp.replace(path)
        return Decomposition(*read_obj(path), path, cached=False, seconds=seconds)
