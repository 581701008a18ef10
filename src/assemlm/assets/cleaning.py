"""Cleaning of reconstructed meshes (e.g. Hunyuan3D outputs): pure functions on trimesh meshes.

Each function takes a mesh, leaves it untouched, and returns ``(cleaned copy, changes)`` where
``changes`` is a list of one-line descriptions for the ingestion report (empty when nothing was
changed). They work in any unit: thresholds are shares of the mesh's own surface area or face
counts. Order that works: :func:`merge_duplicate_vertices` first (connectivity, holes and
bodies are read from shared vertices), then :func:`remove_floaters`, :func:`fill_holes`,
:func:`decimate`; :func:`clean_mesh` runs them so.

Decimation uses quadric error decimation (trimesh's ``simplify_quadric_decimation``) when the
``fast_simplification`` package is installed, else vertex clustering on a regular grid
(:func:`cluster_vertices`): cruder, but real, and the change line names the method used.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from assemlm.geometry.containment import boundary_edges

Changes = list[str]


def _count(n: int, noun: str, plural: str | None = None) -> str:
    """``1 hole``, ``2 holes``."""
    return f"{n} {noun}" if n == 1 else f"{n} {plural or noun + 's'}"


#: Bisection steps of the vertex-clustering grid size.
CLUSTER_STEPS = 40


def merge_duplicate_vertices(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, Changes]:
    """Vertices at the same position merged (texture and normal seams ignored); vertices no face
    uses dropped."""
    out = mesh.copy()
    referenced = np.zeros(len(out.vertices), dtype=bool)
    referenced[np.asarray(out.faces).ravel()] = True
    before = int(referenced.sum())
    out.merge_vertices(merge_tex=True, merge_norm=True)
    out.remove_unreferenced_vertices()
    merged, unused = before - len(out.vertices), len(referenced) - before
    changes = [f"merged {_count(merged, 'duplicate vertex', 'duplicate vertices')}"] if merged else []
    if unused:
        changes.append(f"dropped {_count(unused, 'unused vertex', 'unused vertices')}")
    return out, changes


def remove_floaters(mesh: trimesh.Trimesh, min_share: float) -> tuple[trimesh.Trimesh, Changes]:
    """The largest connected body (by surface area) plus every other body holding at least
    ``min_share`` of the total area; smaller bodies (floating fragments) are dropped. Bodies are
    face-connected components, so merge duplicate vertices first."""
    if not 0 <= min_share < 1:
        raise ValueError(f"min_share must be in [0, 1), got {min_share}")
    bodies = mesh.split(only_watertight=False)
    if len(bodies) <= 1:
        return mesh.copy(), []
    areas = np.array([b.area for b in bodies])
    share = areas / areas.sum()
    largest = int(np.argmax(areas))
    keep = [i for i in range(len(bodies)) if i == largest or share[i] >= min_share]
    dropped = [i for i in range(len(bodies)) if i not in keep]
    out = trimesh.util.concatenate([bodies[i] for i in keep]) if len(keep) > 1 else bodies[largest]
    changes = []
    if dropped:
        changes.append(
            f"removed {_count(len(dropped), 'floating fragment')} ({100 * share[dropped].sum():.2g}% of area)"
        )
    if len(keep) > 1:
        changes.append(f"kept {len(keep)} separate bodies, each at least {100 * min_share:.2g}% of the area")
    return out, changes


def hole_count(mesh: trimesh.Trimesh) -> int:
    """Number of holes: connected loops of boundary edges (edges used by one face only)."""
    boundary = boundary_edges(mesh)
    if len(boundary) == 0:
        return 0
    nodes, local = np.unique(boundary, return_inverse=True)
    local = local.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(len(nodes), len(nodes)))
    return int(connected_components(graph, directed=False)[0])


def fill_holes(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, Changes]:
    """Holes closed with triangle fans (trimesh ``fill_holes``; right for convex holes); the
    change says how many were filled and whether the result is watertight."""
    holes = hole_count(mesh)
    if holes == 0:
        return mesh.copy(), []
    out = mesh.copy()
    trimesh.repair.fill_holes(out, use_fan=True)
    left = hole_count(out)
    state = "watertight" if out.is_watertight else f"not watertight ({left} holes left)"
    filled = _count(holes, "hole") if left == 0 else f"{holes - left} of {_count(holes, 'hole')}"
    return out, [f"filled {filled}: {state}"]


def quadric_decimation_available() -> bool:
    """Whether ``fast_simplification`` (needed by trimesh's quadric decimation) is installed."""
    return importlib.util.find_spec("fast_simplification") is not None


def cluster_vertices(mesh: trimesh.Trimesh, cell: float) -> trimesh.Trimesh:
    """Vertex clustering: vertices in the same grid cell (edge ``cell``, mesh units, grid
    anchored at the lower bound) merged into their mean; faces that collapse or repeat dropped."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    keys = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.ravel()
    centres = np.zeros((len(counts), 3))
    np.add.at(centres, cluster, vertices)
    centres /= counts[:, None]
    faces = cluster[np.asarray(mesh.faces)]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    out = trimesh.Trimesh(vertices=centres, faces=faces[np.sort(first)], process=False)
    out.remove_unreferenced_vertices()
    return out


def decimate_by_clustering(mesh: trimesh.Trimesh, max_faces: int) -> tuple[trimesh.Trimesh, float]:
    """The clustering (:func:`cluster_vertices`) with the most faces not above ``max_faces``,
    found by bisection of the cell size; returns it and the cell size."""
    low, high = 0.0, float(np.linalg.norm(mesh.extents))
    best, best_cell = None, high
    for _ in range(CLUSTER_STEPS):
        cell = (low + high) / 2
        candidate = cluster_vertices(mesh, cell)
        if len(candidate.faces) <= max_faces:
            best, best_cell, high = candidate, cell, cell
        else:
            low = cell
    if best is None:
        best = cluster_vertices(mesh, best_cell)
    return best, best_cell


def decimate(mesh: trimesh.Trimesh, max_faces: int) -> tuple[trimesh.Trimesh, Changes]:
    """At most ``max_faces`` faces: quadric decimation when available, else vertex clustering
    (named in the change, with the watertight state of the result)."""
    if max_faces < 4:
        raise ValueError(f"max_faces must be at least 4, got {max_faces}")
    before = len(mesh.faces)
    if before <= max_faces:
        return mesh.copy(), []
    if quadric_decimation_available():
        out = mesh.simplify_quadric_decimation(face_count=max_faces)
        method = "quadric decimation (fast_simplification)"
    else:
        out, cell = decimate_by_clustering(mesh, max_faces)
        method = f"vertex clustering on a {cell:.3g} grid; fast_simplification is not installed"
    state = "watertight" if out.is_watertight else "not watertight"
    return out, [f"decimated {before} -> {len(out.faces)} faces ({method}): {state}"]


def clean_mesh(
    mesh: trimesh.Trimesh,
    floater_share: float = 0.01,
    close_holes: bool = True,
    max_faces: int | None = None,
) -> tuple[trimesh.Trimesh, Changes]:
    """Merge duplicate vertices, drop floaters below ``floater_share`` of the area, fill holes
    (when ``close_holes``), decimate to ``max_faces`` (when given); all changes in order."""
    mesh, changes = merge_duplicate_vertices(mesh)
    steps = [lambda m: remove_floaters(m, floater_share)]
    if close_holes:
        steps.append(fill_holes)
    if max_faces is not None:
        steps.append(lambda m: decimate(m, max_faces))
    for step in steps:
        mesh, more = step(mesh)
        changes += more
    return mesh, changes
