"""Preview images of stored objects (``assemlm assets preview``): a quick look, not a manual.

One PNG per object: on the left the assembled object, on the right an exploded view (the
base part stays, every other part moves away from it, see :func:`exploded_offsets`),
both from the same fixed three-quarter view (front-right, from above); each part has its own
colour, and a legend lists the parts by index and name.

Rendering: matplotlib (Agg, no display), orthographic, with one ``Poly3DCollection`` of all
faces, so the painter's sort is over every face of every part; faces are split to at most
:data:`MAX_EDGE` (canonical units) first and closed parts lose the faces turned away from the
camera, so the sort rarely errs (it can still at the seam of two touching parts, a few
pixels). Shading is Lambert (``AMBIENT + DIFFUSE * |n . light|``, two-sided so open meshes look
right); faces are outlined in their own colour so no seam lets the background through. Cost
grows with the face count: about 0.3 s for ten thousand faces drawn.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from assemlm.assets.validate import base_part

#: Camera of both views (degrees): a three-quarter view from the front-right (front is -y).
ELEVATION_DEG, AZIMUTH_DEG = 24.0, -58.0
#: Light direction (world frame; normalized on use): from the upper front-left of the camera.
LIGHT = (-0.35, -0.75, 0.9)
AMBIENT, DIFFUSE = 0.35, 0.65
#: Exploded view: a part at distance d from the base part moves EXPLODE_GAP + EXPLODE_SCALE * d
#: further away (canonical units).
EXPLODE_GAP, EXPLODE_SCALE = 0.15, 1.0
#: matplotlib's 3D zoom of the data box in its axes.
ZOOM = 0.9
#: Longest face edge before drawing (canonical units; the painter's sort works per face).
MAX_EDGE = 0.1
#: Default image size (px) and resolution.
DEFAULT_SIZE = (1200, 600)
DPI = 100
#: First colours: matplotlib's tab10, then tab20's light shades; more parts get golden-ratio hues.
PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
    "#aec7e8",
    "#ffbb78",
    "#98df8a",
    "#ff9896",
    "#c5b0d5",
    "#c49c94",
    "#f7b6d2",
    "#c7c7c7",
    "#dbdb8d",
    "#9edae5",
)


def part_colours(count: int) -> np.ndarray:
    """(count, 3) RGB in [0, 1], all distinct: the palette, then evenly spread hues."""
    colours = [tuple(int(h[i : i + 2], 16) / 255 for i in (1, 3, 5)) for h in PALETTE[:count]]
    for k in range(count - len(colours)):
        colours.append(colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.55 + 0.3 * (k % 2), 0.85))
    return np.asarray(colours, dtype=np.float64).reshape(count, 3)


def shade(normals: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """(F, 3) RGB of faces with unit ``normals`` (F, 3) lit by :data:`LIGHT` (Lambert)."""
    light = np.asarray(LIGHT, dtype=np.float64)
    light /= np.linalg.norm(light)
    intensity = AMBIENT + DIFFUSE * np.abs(normals @ light)
    return np.clip(intensity[:, None] * colour[None, :], 0.0, 1.0)


def exploded_offsets(meshes: Sequence[trimesh.Trimesh]) -> np.ndarray:
    """(n, 3) translations of the exploded view (canonical units).

    The base part (DESIGN 3.3: lowest min z) stays. Every other part moves away from the base's
    vertex centroid along the line through its own, by ``EXPLODE_GAP + EXPLODE_SCALE * d`` for
    a part at distance d (parts farther out move farther and stay apart), and at least far
    enough to clear the base along that line by ``EXPLODE_GAP`` (a peg leaves its hole).
    """
    centroids = np.stack([np.asarray(m.vertices).mean(axis=0) for m in meshes])
    base = base_part(list(meshes))
    away = centroids - centroids[base]
    distance = np.linalg.norm(away, axis=1)
    offsets = np.zeros_like(away)
    base_vertices = np.asarray(meshes[base].vertices)
    for i, mesh in enumerate(meshes):
        if i == base or distance[i] <= 1e-12:
            continue
        unit = away[i] / distance[i]
        clear = (base_vertices @ unit).max() - (np.asarray(mesh.vertices) @ unit).min()
        offsets[i] = unit * max(EXPLODE_GAP + EXPLODE_SCALE * distance[i], clear + EXPLODE_GAP)
    return offsets


def view_direction() -> np.ndarray:
    """Unit vector from the scene towards the camera (orthographic, world frame)."""
    e, a = np.radians(ELEVATION_DEG), np.radians(AZIMUTH_DEG)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def drawable_triangles(mesh: trimesh.Trimesh, max_edge: float = MAX_EDGE) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3, 3) triangles of ``mesh`` to draw and their (F, 3) unit normals: faces split to
    edges of at most ``max_edge``; for a closed mesh only the faces turned to the camera (the
    others are hidden anyway, and dropping them spares the painter's sort)."""
    vertices, faces = trimesh.remesh.subdivide_to_size(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), max_edge, max_iter=8
    )
    triangles = vertices[faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    if mesh.is_watertight and mesh.is_winding_consistent:
        sign = 1.0 if mesh.volume >= 0 else -1.0  # outward normals
        keep = sign * (normals @ view_direction()) > 0
        triangles, normals = triangles[keep], normals[keep]
    return triangles, normals


def draw_view(
    ax, parts: Sequence[tuple[np.ndarray, np.ndarray]], colours: np.ndarray, offsets: np.ndarray, title: str
) -> None:
    """Draw the parts (triangles, normals), each moved by its offset, into the 3D axes ``ax``."""
    triangles = np.concatenate([t + o for (t, _), o in zip(parts, offsets)])
    face_rgb = np.concatenate([shade(n, c) for (_, n), c in zip(parts, colours)])
    ax.add_collection3d(Poly3DCollection(triangles, facecolors=face_rgb, edgecolors=face_rgb, linewidths=0.6))
    points = triangles.reshape(-1, 3)
    lo, hi = points.min(axis=0), points.max(axis=0)
    sides = np.maximum(hi - lo, 0.02 * float((hi - lo).max()) + 1e-12)  # flat objects too
    centre = (lo + hi) / 2
    ax.set_xlim(centre[0] - sides[0] / 2, centre[0] + sides[0] / 2)
    ax.set_ylim(centre[1] - sides[1] / 2, centre[1] + sides[1] / 2)
    ax.set_zlim(centre[2] - sides[2] / 2, centre[2] + sides[2] / 2)
    ax.set_box_aspect(tuple(sides), zoom=ZOOM)  # equal scale on all axes, box fills the view
    ax.view_init(elev=ELEVATION_DEG, azim=AZIMUTH_DEG)
    ax.set_proj_type("ortho")
    ax.set_axis_off()
    ax.set_title(title)


def render_preview(
    meshes: Sequence[trimesh.Trimesh],
    names: Sequence[str],
    out: Path,
    size: tuple[int, int] = DEFAULT_SIZE,
    title: str = "",
) -> Path:
    """Write the preview PNG of one assembled object (parts in canonical units) to ``out``:
    exactly ``size`` = (width, height) pixels. Returns ``out``."""
    if len(meshes) != len(names) or not meshes:
        raise ValueError(f"{len(names)} names for {len(meshes)} meshes")
    width, height = size
    if width < 200 or height < 150:
        raise ValueError(f"preview size {width}x{height} px is too small (at least 200x150)")
    colours = part_colours(len(meshes))
    parts = [drawable_triangles(m) for m in meshes]
    figure = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(figure)
    figure.subplots_adjust(left=0.0, right=1.0, top=0.9, bottom=0.14, wspace=0.0)
    views = (("assembled", np.zeros((len(meshes), 3))), ("exploded", exploded_offsets(meshes)))
    for k, (label, offsets) in enumerate(views):
        draw_view(figure.add_subplot(1, 2, k + 1, projection="3d"), parts, colours, offsets, label)
    handles = [Patch(facecolor=c, edgecolor="black", label=f"{i}: {n}") for i, (n, c) in enumerate(zip(names, colours))]
    figure.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), frameon=False, fontsize="small")
    if title:
        figure.suptitle(title)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, format="png", dpi=DPI)
    return out
