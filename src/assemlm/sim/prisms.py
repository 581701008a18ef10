"""Exact convex pieces of axis-layered solids (the ``auto`` decomposition tries them first).

A solid whose every face is perpendicular to one axis (its caps) or parallel to it (its
walls) is, between two consecutive levels of its vertices along that axis, the extrusion of
one planar cross-section (a polygon with holes). Cutting each cross-section into convex
polygons (constrained Delaunay triangles merged while the union stays convex,
Hertel-Mehlhorn style) and extruding them gives convex prisms whose union is the solid
exactly: slabs with bored holes, boxes with tunnels, pegs and rails, most procedural parts,
whose clearances (0.5 mm around a 5 mm peg) no approximate decomposition keeps.
"""

from __future__ import annotations

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon

#: |normal . axis| below this is a wall, above 1 - this a cap.
_AXIS_TOL = 1e-9


def layer_axis(mesh: trimesh.Trimesh) -> int | None:
    """The axis (0, 1, 2) every face is perpendicular or parallel to, or None."""
    normals = np.abs(mesh.face_normals)
    for axis in range(3):
        n = normals[:, axis]
        if np.all((n < _AXIS_TOL) | (n > 1 - _AXIS_TOL)):
            return axis
    return None


def _cross_section(mesh: trimesh.Trimesh, axis: int, level: float) -> shapely.MultiPolygon | Polygon | None:
    """The solid's cut at ``level`` along ``axis``, in the plane's (axis+1, axis+2) coordinates."""
    normal = np.eye(3)[axis]
    lines = trimesh.intersections.mesh_plane(mesh, normal, normal * level)
    if not len(lines):
        return None
    plane = [(axis + 1) % 3, (axis + 2) % 3]
    # the cut's end points, computed per triangle, agree only to rounding: snap them to a grid
    # far below any feature, then node the segments so that they close into rings
    grid = 1e-9 * float(np.ptp(mesh.vertices, axis=0).max())
    segments = shapely.set_precision(shapely.multilinestrings(lines[:, :, plane]), grid)
    faces = shapely.get_parts(shapely.polygonize(shapely.get_parts(shapely.node(segments))))
    # every face of the arrangement comes back, a hole's too: the material is the even-odd
    # combination of the faces' outer rings
    solid = None
    for face in faces:
        filled = Polygon(face.exterior)
        solid = filled if solid is None else solid.symmetric_difference(filled)
    return solid


def convex_parts(polygon: Polygon) -> list[Polygon]:
    """Convex polygons whose union is ``polygon`` (holes allowed): its constrained Delaunay
    triangles, merged across each shared edge once where the union stays convex
    (Hertel-Mehlhorn: at most four times the fewest pieces)."""
    polygon = shapely.simplify(polygon, 0.0)  # drop collinear vertices (cut points on wall diagonals)
    triangles = [t for t in shapely.get_parts(shapely.constrained_delaunay_triangles(polygon)) if t.area > 0]
    pieces = dict(enumerate(triangles))
    owners: dict[frozenset, list[int]] = {}
    for k, triangle in pieces.items():
        ring = [tuple(c) for c in triangle.exterior.coords[:-1]]
        for a, b in zip(ring, ring[1:] + ring[:1]):
            owners.setdefault(frozenset((a, b)), []).append(k)
    root = {k: k for k in pieces}

    def find(k: int) -> int:
        while root[k] != k:
            k = root[k]
        return k

    for shared in (ks for ks in owners.values() if len(ks) == 2):
        a, b = find(shared[0]), find(shared[1])
        if a == b:
            continue
        union = pieces[a].union(pieces[b])
        if union.geom_type == "Polygon" and union.convex_hull.area - union.area <= 1e-9 * union.area:
            pieces[a] = shapely.simplify(union, 0.0)
            del pieces[b]
            root[b] = a
    return list(pieces.values())


def layered_prisms(mesh: trimesh.Trimesh) -> list[np.ndarray] | None:
    """The solid as exact convex prisms (vertex arrays), or None when it is not axis-layered
    (or the prisms' volume does not match the mesh's)."""
    axis = layer_axis(mesh) if mesh.is_volume else None
    if axis is None:
        return None
    levels = np.unique(np.round(mesh.vertices[:, axis], 12))
    layers: list[list] = []  # [lo, hi, section]; consecutive equal sections are one layer
    for lo, hi in zip(levels[:-1], levels[1:]):
        section = _cross_section(mesh, axis, (lo + hi) / 2)
        if section is None or section.is_empty:
            continue
        if layers and layers[-1][1] == lo and layers[-1][2].equals(section):
            layers[-1][1] = hi
        else:
            layers.append([lo, hi, section])
    plane = [(axis + 1) % 3, (axis + 2) % 3]
    prisms, volume = [], 0.0
    for lo, hi, section in layers:
        for polygon in shapely.get_parts(section):
            for piece in convex_parts(polygon):
                ring = np.asarray(piece.exterior.coords)[:-1]
                points = np.zeros((2 * len(ring), 3))
                points[:, plane] = np.concatenate([ring, ring])
                points[: len(ring), axis], points[len(ring) :, axis] = lo, hi
                prisms.append(points)
                volume += piece.area * (hi - lo)
    if not prisms or abs(volume - mesh.volume) > 1e-6 * abs(mesh.volume):
        return None
    return prisms
