"""Manual-style images of assembly states: a CPU, in-process renderer (DESIGN 7).

One :class:`ManualCamera` per object (three-quarter view from the front right and above,
framing the whole ASSEMBLED object with a margin, the same for every state), one
:func:`render_state` per assembly state (colour, depth, per-pixel part ids) through pybullet's
TinyRenderer in a headless ``DIRECT`` client, and three styles built from that one render:

- :func:`freestyle`: shaded parts plus black feature lines (silhouettes and part boundaries
  from segmentation jumps, creases from depth jumps and from normals computed from the depth
  buffer);
- :func:`non_freestyle`: the shaded parts only;
- :func:`lineart`: the same black lines on white, no shading; the new part's lines in the
  accent colour over a pale tint of it.

Parts are rendered once per state in white and coloured afterwards from the grey shade and
the per-pixel part ids (:func:`colourise`), so one render gives both images that show a state:
step k's *before* image (parts ``order[:k]``, soft near-grey tints, nothing highlighted) and
step k - 1's *after* image (the same parts, its new part in a saturated accent colour);
:func:`manual_steps` builds every step's six PNGs that way.

A visibility floor keeps the new part visible in every after image, also where it is hidden
or thinner than a pixel: when fewer than :data:`MIN_NEW_PART_PIXELS` of its pixels show in
the accent colour clear of black lines (:func:`needs_floor`), its projected footprint, seen
or hidden, grown by a pixel (a band along the outline of wide parts), is painted in the accent
on top, in all three styles (:func:`floor_halo`). :class:`StepManuals` records per step the
share of the after image the new part covers, whether any of it is seen, and whether the
floor was applied.

:func:`encode_png` gives deterministic PNG bytes; rendering is deterministic too (same
inputs, byte-identical PNGs).
"""

from __future__ import annotations

import hashlib
import io
import math
import tempfile
import threading
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, ImageDraw

from assemlm.bullet import pb as p

#: Accent colour of the new part (saturated orange), RGB in [0, 1].
ACCENT_RGB = (0.95, 0.42, 0.08)
#: Lineart's fill of the new part: one part accent to three parts white, RGB in [0, 1].
ACCENT_TINT_RGB = tuple(0.75 + 0.25 * c for c in ACCENT_RGB)
#: The visibility floor: every after image shows at least this many pixels of the new part
#: in the accent colour (clear of black lines); below it, :func:`floor_halo` is painted.
MIN_NEW_PART_PIXELS = 16
#: Soft, near-grey tints of the other parts, cycled by part index.
PART_RGBS = (
    (0.84, 0.84, 0.84),
    (0.80, 0.82, 0.86),
    (0.86, 0.84, 0.80),
    (0.81, 0.85, 0.81),
    (0.85, 0.81, 0.84),
)
BACKGROUND = 255
LINE = 0
#: Camera defaults: azimuth (degrees, from +x towards +y), elevation above the ground plane,
#: vertical field of view (narrow perspective) and framing margin (fraction of the half
#: image left free around the object). -50 degrees puts the camera at the front right (front is
#: -y, the direction the instructions call "front"), as assembly manuals show objects.
AZIMUTH_DEG = -50.0
ELEVATION_DEG = 30.0
FOV_DEG = 20.0
MARGIN = 0.08
#: Crease threshold: neighbouring depth-buffer normals more than this apart make a line.
CREASE_DEG = 35.0
#: Depth jump (in pixel footprints) inside one part that makes a line.
DEPTH_JUMP_PIXELS = 8.0
PNG_COMPRESS_LEVEL = 1

_LIGHT = dict(lightAmbientCoeff=0.55, lightDiffuseCoeff=0.45, lightSpecularCoeff=0.0, shadow=0)


@dataclass(frozen=True)
class ManualCamera:
    """A fixed perspective camera (OpenGL conventions, square image)."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_deg: float
    near: float
    far: float

    @property
    def view_matrix(self) -> list[float]:
        """Column-major 4x4 view matrix, as pybullet takes it."""
        return list(p.computeViewMatrix(self.eye, self.target, self.up))

    @property
    def projection_matrix(self) -> list[float]:
        return list(p.computeProjectionMatrixFOV(self.fov_deg, 1.0, self.near, self.far))

    @property
    def light_direction(self) -> list[float]:
        """Key light from above, over the viewer's left shoulder (world frame)."""
        eye, target = np.asarray(self.eye), np.asarray(self.target)
        back = (eye - target) / np.linalg.norm(eye - target)
        right = np.cross(back, np.asarray(self.up))
        right /= np.linalg.norm(right)
        light = back - 0.6 * right + np.array([0.0, 0.0, 1.0])
        return (light / np.linalg.norm(light)).tolist()

    def project(self, points: np.ndarray, size: int) -> np.ndarray:
        """Pixel coordinates (column, row; continuous, 0..size at the image edges) of world
        points ``(N, 3)``."""
        view = np.asarray(self.view_matrix).reshape(4, 4).T
        proj = np.asarray(self.projection_matrix).reshape(4, 4).T
        homog = np.c_[np.asarray(points, float), np.ones(len(points))]
        clip = homog @ (proj @ view).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1.0) * 0.5 * size, (1.0 - ndc[:, 1]) * 0.5 * size]


def camera_for(
    meshes: list[trimesh.Trimesh],
    azimuth_deg: float = AZIMUTH_DEG,
    elevation_deg: float = ELEVATION_DEG,
    fov_deg: float = FOV_DEG,
    margin: float = MARGIN,
) -> ManualCamera:
    """The manual camera of one object: looks at the centre of the assembled object's
    bounding box from a three-quarter view above, at the nearest distance where every
    vertex of every part lies inside the image with ``margin`` left free."""
    vertices = np.concatenate([np.asarray(m.vertices, float) for m in meshes])
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    target = (lo + hi) / 2.0
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    back = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up_world = np.array([0.0, 0.0, 1.0])
    right = np.cross(up_world, back)
    right /= np.linalg.norm(right)
    up_cam = np.cross(back, right)
    rel = vertices - target
    lateral = np.maximum(np.abs(rel @ right), np.abs(rel @ up_cam))
    toward = rel @ back  # how far each vertex is in front of the target, towards the eye
    tan_half = math.tan(math.radians(fov_deg) / 2.0) * (1.0 - margin)
    # |lateral| / (d - toward) <= tan_half  <=>  d >= toward + |lateral| / tan_half
    distance = float(np.max(toward + lateral / tan_half))
    radius = float(np.linalg.norm(rel, axis=1).max())
    eye = target + distance * back
    near = max(1e-3, distance - 1.05 * radius)
    far = distance + 1.05 * radius
    return ManualCamera(
        eye=tuple(float(x) for x in eye),
        target=tuple(float(x) for x in target),
        up=(0.0, 0.0, 1.0),
        fov_deg=float(fov_deg),
        near=float(near),
        far=float(far),
    )


#: Manual views tried in turn (azimuth, elevation; degrees): front right, front left, both
#: from lower down (under a table top), then from higher up (into a box). The first that
#: shows every new part well enough wins.
VIEW_CANDIDATES = tuple(
    (azimuth, elevation) for elevation in (ELEVATION_DEG, 15.0, 55.0) for azimuth in (AZIMUTH_DEG, -180.0 - AZIMUTH_DEG)
)
#: Probe render size and the share of its pixels a new part must cover to count as shown.
PROBE_SIZE = 64
MIN_VISIBLE_SHARE = 0.002


def new_part_visibility(
    meshes: list[trimesh.Trimesh], order: list[int], camera: ManualCamera, size: int = PROBE_SIZE
) -> list[float]:
    """For each step k = 1..K-1: the share of the image's pixels where part ``order[k]`` is
    seen (not hidden by the parts before it) in the state after the step."""
    shares = []
    for k in range(1, len(order)):
        r = render_state(meshes, list(order[: k + 1]), order[k], camera, size)
        shares.append(float(np.mean(r.segmentation == order[k])))
    return shares


def manual_camera(meshes: list[trimesh.Trimesh], order: list[int]) -> ManualCamera:
    """The fixed camera of one object's manual: the first of :data:`VIEW_CANDIDATES` in which
    every step's new part covers at least :data:`MIN_VISIBLE_SHARE` of a probe render (a leg
    behind a table's front legs is not), else the candidate whose worst step shows most."""
    best, best_share = None, -1.0
    for azimuth, elevation in VIEW_CANDIDATES:
        camera = camera_for(meshes, azimuth_deg=azimuth, elevation_deg=elevation)
        worst = min(new_part_visibility(meshes, order, camera), default=1.0)
        if worst >= MIN_VISIBLE_SHARE:
            return camera
        if worst > best_share:
            best, best_share = camera, worst
    return best


@dataclass(frozen=True)
class StateRender:
    """One rendered assembly state: ``shade`` (size x size uint8, the grey level of the parts
    rendered in white, 255 on the background), ``depth`` (size x size float32 camera
    distance along the view axis, ``inf`` on the background), ``segmentation`` (size x size
    int32 part index, -1 on the background), what was rendered, and :attr:`rgb`, the
    colour image."""

    shade: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    camera: ManualCamera
    present: tuple[int, ...]
    new_part: int | None

    @property
    def size(self) -> int:
        return int(self.shade.shape[0])

    @cached_property
    def rgb(self) -> np.ndarray:
        """Size x size x 3 uint8, white background, parts coloured by :func:`colourise`."""
        return colourise(self.shade, self.segmentation, self.new_part)

    @property
    def new_part_mask(self) -> np.ndarray:
        """Where the new part is seen (size x size bool; all False without one)."""
        if self.new_part is None:
            return np.zeros(self.segmentation.shape, dtype=bool)
        return self.segmentation == self.new_part


def write_flat_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """Write ``mesh`` as a Wavefront OBJ whose every face uses its own face normal at all three
    corners (flat-shaded faces, crisp box edges), vertex positions shared."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64) + 1
    face_normal = np.arange(1, len(faces) + 1, dtype=np.int64)[:, None]
    corners = np.stack([faces, np.broadcast_to(face_normal, faces.shape)], axis=-1).reshape(len(faces), 6)
    with open(path, "w", encoding="ascii") as out:
        for line, rows in (
            ("v %.17g %.17g %.17g\n", vertices),
            ("vn %.17g %.17g %.17g\n", normals),
            ("f %d//%d %d//%d %d//%d\n", corners),
        ):
            out.write((line * len(rows)) % tuple(rows.ravel().tolist()))


class _Renderer:
    """This thread's pybullet client, showing one object at a time.

    Each object gets a fresh client, and its parts' visual shapes are loaded from OBJ files:
    pybullet 3.2.7 keeps a reference to every Python list passed to ``createVisualShape``
    and, after ``resetSimulation``, the memory of the meshes it loaded, so a long-lived
    client grew by megabytes per object (a shard worker by gigabytes per shard); a
    disconnect frees the meshes, and files leave no Python objects behind."""

    def __init__(self) -> None:
        self.client: int | None = None
        self.key: tuple | None = None
        self.shapes: dict[int, int] = {}
        self.meshes: list[trimesh.Trimesh] = []

    def set_object(self, meshes: list[trimesh.Trimesh]) -> None:
        digest = hashlib.sha1()
        for m in meshes:
            digest.update(np.ascontiguousarray(m.vertices, dtype=np.float64).tobytes())
            digest.update(np.ascontiguousarray(m.faces, dtype=np.int64).tobytes())
            digest.update(b"|")
        key = (len(meshes), digest.hexdigest())
        if key == self.key:
            return
        self.close()
        self.client = p.connect(p.DIRECT)
        self.key, self.shapes, self.meshes = key, {}, list(meshes)

    def close(self) -> None:
        """Disconnect the client (freeing the object's meshes)."""
        if self.client is not None:
            p.disconnect(physicsClientId=self.client)
            self.client = None
        self.key, self.shapes, self.meshes = None, {}, []

    def shape(self, part: int) -> int:
        """The visual shape of ``part`` (created once per object; bodies set its colour)."""
        if part not in self.shapes:
            # pybullet reads the file here, once: it is not needed afterwards.
            with tempfile.TemporaryDirectory(prefix="assemlm-render-") as mesh_dir:
                path = Path(mesh_dir) / f"part_{part}.obj"
                write_flat_obj(self.meshes[part], path)
                self.shapes[part] = p.createVisualShape(p.GEOM_MESH, fileName=str(path), physicsClientId=self.client)
        return self.shapes[part]

    def body(self, part: int) -> int:
        """A new body showing ``part`` in the assembled pose, in white."""
        body = p.createMultiBody(baseVisualShapeIndex=self.shape(part), physicsClientId=self.client)
        p.changeVisualShape(body, -1, rgbaColor=[1.0, 1.0, 1.0, 1.0], physicsClientId=self.client)
        return body


_LOCAL = threading.local()


def _renderer() -> _Renderer:
    """This thread's renderer (pybullet clients are not shared across threads: a Dask worker
    may run several tasks at once)."""
    if getattr(_LOCAL, "renderer", None) is None:
        _LOCAL.renderer = _Renderer()
    return _LOCAL.renderer


def render_state(
    meshes: list[trimesh.Trimesh],
    present: list[int],
    new_part: int | None,
    camera: ManualCamera,
    size: int,
) -> StateRender:
    """Render the parts ``present`` (indices into ``meshes``, all in the assembled pose) with
    ``new_part`` (one of them, or ``None``) highlighted; :func:`highlighted` gives the same
    render with another highlight, without rendering again."""
    if new_part is not None and new_part not in present:
        raise ValueError(f"new part {new_part} is not among the present parts {present}")
    if size < 8:
        raise ValueError(f"image size {size} too small")
    renderer = _renderer()
    renderer.set_object(meshes)
    client = renderer.client
    bodies: dict[int, int] = {}
    try:
        for part in sorted(set(present)):
            bodies[renderer.body(part)] = part
        _, _, rgba, depth_buffer, seg_raw = p.getCameraImage(
            size,
            size,
            camera.view_matrix,
            camera.projection_matrix,
            lightDirection=camera.light_direction,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=client,
            **_LIGHT,
        )
    finally:
        for body in bodies:
            p.removeBody(body, physicsClientId=client)
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)
    depth_buffer = np.asarray(depth_buffer, dtype=np.float32).reshape(size, size)
    seg_raw = np.asarray(seg_raw).reshape(size, size)
    # Body ids -> part indices through a lookup table; index 0 is the background (-1).
    lut = np.full(max(bodies, default=0) + 2, -1, dtype=np.int32)
    for body, part in bodies.items():
        lut[body + 1] = part
    segmentation = lut[np.clip(seg_raw, -1, len(lut) - 2) + 1]
    foreground = segmentation >= 0
    near, far = np.float32(camera.near), np.float32(camera.far)
    depth = np.where(foreground, far * near / (far - (far - near) * depth_buffer), np.float32(np.inf))
    shade = np.where(foreground, rgba[..., 0], np.uint8(BACKGROUND)).astype(np.uint8)
    return StateRender(shade, depth, segmentation, camera, tuple(sorted(set(present))), new_part)


def colourise(shade: np.ndarray, segmentation: np.ndarray, new_part: int | None) -> np.ndarray:
    """The colour image (size x size x 3 uint8) of parts rendered in white: each part's grey
    ``shade`` (size x size uint8) times its colour (one of :data:`PART_RGBS` by part index, the
    accent for ``new_part``), rounded down, never below 16 (pure black is reserved for
    lines); white where ``segmentation`` (size x size part index) is -1. TinyRenderer's
    shading is linear in the colour: this is within one level of rendering in colour."""
    n_parts = max(int(segmentation.max()) + 1, 0 if new_part is None else new_part + 1)
    colours = np.array([PART_RGBS[i % len(PART_RGBS)] for i in range(n_parts)], dtype=np.float32).reshape(-1, 3)
    if new_part is not None:
        colours[new_part] = ACCENT_RGB
    levels = np.arange(256, dtype=np.float32)[None, :, None]
    table = np.maximum(np.floor(levels * colours[:, None, :]), 16).astype(np.uint8)  # (part, shade, RGB)
    table = np.concatenate([np.full((1, 256, 3), BACKGROUND, dtype=np.uint8), table])  # row 0: background
    index = (segmentation + 1) * 256 + shade
    return np.take(table.reshape(-1, 3), index, axis=0)


def highlighted(r: StateRender, new_part: int | None) -> StateRender:
    """The render ``r`` with ``new_part`` (one of its present parts, or ``None``) highlighted."""
    if new_part is not None and new_part not in r.present:
        raise ValueError(f"new part {new_part} is not among the present parts {r.present}")
    return replace(r, new_part=new_part)


def _normals_from_depth(depth: np.ndarray, r: StateRender, rows: slice, cols: slice) -> tuple[np.ndarray, ...]:
    """Camera-space unit normals of the window ``depth = r.depth[rows, cols]``, as three
    float32 component arrays of its shape: the cross product of the central differences of
    the unprojected points down a column and along a row. The window's one-pixel border is
    left zero."""
    size = r.size
    tan_half = np.float32(math.tan(math.radians(r.camera.fov_deg) / 2.0))
    centres = ((np.arange(size, dtype=np.float32) + 0.5) / size * 2.0 - 1.0) * tan_half
    cu, cv = centres[cols], -centres[rows]  # x / z per column, y / z per row (rows go down)
    z = np.where(np.isfinite(depth), depth, np.float32(0.0)).astype(np.float32)
    # The point is (cu * z, cv * z, -z); u: along a row (columns), v: down a column (rows).
    dzu = z[1:-1, 2:] - z[1:-1, :-2]
    ux, uy, uz = cu[2:] * z[1:-1, 2:] - cu[:-2] * z[1:-1, :-2], cv[1:-1, None] * dzu, -dzu
    dzv = z[2:, 1:-1] - z[:-2, 1:-1]
    vx, vy, vz = cu[1:-1] * dzv, cv[2:, None] * z[2:, 1:-1] - cv[:-2, None] * z[:-2, 1:-1], -dzv
    nx, ny, nz = vy * uz - vz * uy, vz * ux - vx * uz, vx * uy - vy * ux
    inv = np.float32(1.0) / np.maximum(np.sqrt(nx * nx + ny * ny + nz * nz), np.float32(1e-12))
    out = []
    for component in (nx, ny, nz):
        full = np.zeros(depth.shape, dtype=np.float32)
        full[1:-1, 1:-1] = component * inv
        out.append(full)
    return tuple(out)


def _foreground_window(foreground: np.ndarray, pad: int = 2) -> tuple[slice, slice]:
    """Rows and columns of the foreground's bounding box, ``pad`` pixels wider (clipped)."""
    rows, cols = np.flatnonzero(foreground.any(axis=1)), np.flatnonzero(foreground.any(axis=0))
    if not len(rows):
        return slice(0, 0), slice(0, 0)
    h, w = foreground.shape
    return (
        slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, h)),
        slice(max(cols[0] - pad, 0), min(cols[-1] + pad + 1, w)),
    )


def _pairs(a: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Views of the neighbour pairs of ``a`` along ``axis`` (rows: axis 0, columns: 1):
    ``first[i]`` and ``second[i]`` are adjacent pixels."""
    if axis == 1:
        return a[:, :-1], a[:, 1:]
    return a[:-1], a[1:]


def _triples(a: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Views of the two neighbours either side of every interior pixel along ``axis``."""
    if axis == 1:
        return a[:, :-2], a[:, 2:]
    return a[:-2], a[2:]


def _interior(a: np.ndarray, axis: int) -> np.ndarray:
    return a[:, 1:-1] if axis == 1 else a[1:-1]


def feature_lines(r: StateRender) -> np.ndarray:
    """Boolean line mask (size x size): silhouettes and part boundaries (segmentation
    changes, drawn on the nearer side), depth jumps inside a part (drawn on the nearer side)
    and creases (depth-buffer normals of the pixels either side more than ``CREASE_DEG``
    apart). Every test runs on neighbour pairs/triples as array views (no shifted copies)."""
    size = r.size
    lines_full = np.zeros((size, size), dtype=bool)
    rows, cols = _foreground_window(r.segmentation >= 0)  # lines lie on the foreground only
    seg, depth, lines = r.segmentation[rows, cols], r.depth[rows, cols], lines_full[rows, cols]
    if seg.shape[0] < 3 or seg.shape[1] < 3:
        return lines_full
    footprint = 2.0 * math.tan(math.radians(r.camera.fov_deg) / 2.0) / size
    jump = np.float32(DEPTH_JUMP_PIXELS * footprint)  # relative to the depth
    with np.errstate(invalid="ignore"):
        for axis in (0, 1):
            (s0, s1), (d0, d1) = _pairs(seg, axis), _pairs(depth, axis)
            l0, l1 = _pairs(lines, axis)
            differ = s0 != s1
            # Boundaries: the nearer pixel of a differently labelled pair (background: inf).
            l0 |= differ & (s0 >= 0) & (d0 <= d1)
            l1 |= differ & (s1 >= 0) & (d1 <= d0)
            # Depth jumps inside one part, relative to the nearer pixel's depth.
            same = ~differ & (s0 >= 0)
            l0 |= same & (d1 - d0 > jump * d0)
            l1 |= same & (d0 - d1 > jump * d1)
        nx, ny, nz = _normals_from_depth(depth, r, rows, cols)
        cos_crease = np.float32(math.cos(math.radians(CREASE_DEG)))
        for axis in (0, 1):
            (sa, sb), (da, db) = _triples(seg, axis), _triples(depth, axis)
            sc, dc = _interior(seg, axis), _interior(depth, axis)
            smooth = (np.abs(da - dc) < jump * dc) & (np.abs(db - dc) < jump * dc)
            ok = (sc >= 0) & (sa == sc) & (sb == sc) & smooth
            dot = sum(a * b for a, b in (_triples(n, axis) for n in (nx, ny, nz)))
            _interior(lines, axis)[...] |= ok & (dot < cos_crease)
    lines = lines_full
    for _ in range(size // 400):  # about one pixel of line width per 400 px of image
        lines[:, 1:] |= lines[:, :-1].copy()
        lines[1:] |= lines[:-1].copy()
    return lines


def _rgb8(rgb: tuple[float, float, float]) -> np.ndarray:
    return np.array([round(255 * c) for c in rgb], dtype=np.uint8)


def _paint(image: np.ndarray, halo: np.ndarray | None) -> np.ndarray:
    """``image`` with the floor's ``halo`` (size x size bool, or None) painted in the accent."""
    if halo is not None:
        image[halo] = _rgb8(ACCENT_RGB)
    return image


def non_freestyle(r: StateRender, halo: np.ndarray | None = None) -> np.ndarray:
    """Shaded parts on white, no lines (size x size x 3 uint8); ``halo``: see :func:`floor_halo`."""
    return _paint(r.rgb.copy(), halo)


def freestyle(r: StateRender, lines: np.ndarray | None = None, halo: np.ndarray | None = None) -> np.ndarray:
    """Shaded parts on white with black feature lines (size x size x 3 uint8)."""
    mask = feature_lines(r) if lines is None else lines
    image = r.rgb.copy()
    image[mask] = LINE
    return _paint(image, halo)


def lineart(r: StateRender, lines: np.ndarray | None = None, halo: np.ndarray | None = None) -> np.ndarray:
    """Feature lines on white, no shading (size x size x 3 uint8): black, except on the new
    part, whose lines are in the accent colour over a pale accent tint (:data:`ACCENT_TINT_RGB`).
    Without a new part, only 0 and 255."""
    mask = feature_lines(r) if lines is None else lines
    new = r.new_part_mask
    image = np.full((r.size, r.size, 3), BACKGROUND, dtype=np.uint8)
    image[new] = _rgb8(ACCENT_TINT_RGB)
    image[mask] = LINE
    image[mask & new] = _rgb8(ACCENT_RGB)
    return _paint(image, halo)


def all_styles(
    r: StateRender, lines: np.ndarray | None = None, halo: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """The three styles of one render, computing the line mask once (unless given)."""
    lines = feature_lines(r) if lines is None else lines
    return {
        "freestyle": freestyle(r, lines, halo),
        "non_freestyle": non_freestyle(r, halo),
        "lineart": lineart(r, lines, halo),
    }


def _dilate(mask: np.ndarray) -> np.ndarray:
    """``mask`` grown by one pixel (3 x 3 square)."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    grown = out.copy()
    out[:, 1:] |= grown[:, :-1]
    out[:, :-1] |= grown[:, 1:]
    return out


def _erode(mask: np.ndarray) -> np.ndarray:
    """``mask`` shrunk by one pixel (3 x 3 square)."""
    return ~_dilate(~mask)


#: Shift (columns, rows; px) from :meth:`ManualCamera.project` to PIL's drawing coordinates
#: at which PIL's filled triangles cover TinyRenderer's pixels of a part: measured over
#: boxes, a sphere and the chair sample at 32-128 px, they missed 30 of some 50,000.
_PIL_SHIFT = np.array([0.5, -0.5])


def footprint(mesh: trimesh.Trimesh, camera: ManualCamera, size: int) -> np.ndarray:
    """The pixels (size x size bool) of ``mesh``'s projection, seen or hidden: every
    projected triangle filled with its outline, so a part thinner than a pixel still leaves
    a connected one-pixel trace."""
    uv = camera.project(np.asarray(mesh.vertices, float), size) + _PIL_SHIFT
    image = Image.new("1", (size, size), 0)
    draw = ImageDraw.Draw(image)
    for triangle in uv[np.asarray(mesh.faces)].tolist():
        draw.polygon([tuple(corner) for corner in triangle], fill=1, outline=1)
    return np.asarray(image, dtype=bool)


def needs_floor(r: StateRender, lines: np.ndarray) -> bool:
    """Whether the after image ``r`` shows fewer than :data:`MIN_NEW_PART_PIXELS` pixels of
    its new part clear of the feature ``lines`` (size x size bool): hidden, too small, or
    so thin that lines cover it."""
    return int(np.count_nonzero(r.new_part_mask & ~lines)) < MIN_NEW_PART_PIXELS


def floor_halo(r: StateRender, mesh: trimesh.Trimesh) -> np.ndarray:
    """The visibility floor's accent pixels (size x size bool) for the new part of ``r``
    (whose mesh is ``mesh``): its projected :func:`footprint`, seen or hidden, grown by one
    pixel, less the core of regions wider than seven pixels (those show as a three-pixel
    band along the outline, not a solid shape over the parts in front), grown further until
    it and the seen part cover :data:`MIN_NEW_PART_PIXELS`; never on the seen pixels of the
    new part, which keep their look."""
    seen = r.new_part_mask
    shape = footprint(mesh, r.camera, r.size) | seen
    core = _dilate(_erode(_erode(_erode(shape))))
    halo = _dilate(shape) & ~core & ~seen
    for _ in range(r.size):
        if np.count_nonzero(halo | seen) >= MIN_NEW_PART_PIXELS or not (halo | seen).any():
            break
        halo = _dilate(halo | seen) & ~seen
    return halo


@dataclass(frozen=True)
class StepManuals:
    """The manual images of one assembly step and how its new part shows in them.

    ``images[state][style]``: PNG bytes, ``state`` in ("before", "after"), ``style`` in
    ("freestyle", "non_freestyle", "lineart"). ``new_part_share``: the share of the after
    image's pixels where the new part is seen (before the floor); ``new_part_visible``:
    whether it is seen at all (at least one pixel) before the floor; ``floor_applied``:
    whether :func:`floor_halo` was painted (:func:`needs_floor`)."""

    images: dict[str, dict[str, bytes]]
    new_part_share: float
    new_part_visible: bool
    floor_applied: bool


def _pngs(images: dict[str, np.ndarray]) -> dict[str, bytes]:
    return {style: encode_png(image) for style, image in images.items()}


def manual_steps(
    meshes: list[trimesh.Trimesh], order: list[int], size: int, camera: ManualCamera | None = None
) -> dict[int, StepManuals]:
    """The manuals of steps k = 1..K-1 (keys) of an object with parts ``meshes`` assembled in
    ``order``, from one fixed camera (default :func:`manual_camera`), ``size`` px square.
    before(k): parts ``order[:k]``, nothing highlighted; after(k): parts ``order[:k + 1]``,
    ``order[k]`` in the accent colour, with the visibility floor where needed. One render
    and one line mask per assembly state serve both images that show it."""
    camera = manual_camera(meshes, order) if camera is None else camera
    steps: dict[int, StepManuals] = {}
    before: dict[str, bytes] = {}
    for s in range(len(order)):
        plain = render_state(meshes, list(order[: s + 1]), None, camera, size)
        lines = feature_lines(plain)
        if s:
            after = highlighted(plain, order[s])
            floor = needs_floor(after, lines)
            halo = floor_halo(after, meshes[order[s]]) if floor else None
            seen = after.new_part_mask
            steps[s] = StepManuals(
                images={"before": before, "after": _pngs(all_styles(after, lines, halo))},
                new_part_share=float(np.mean(seen)),
                new_part_visible=bool(seen.any()),
                floor_applied=floor,
            )
        if s < len(order) - 1:
            before = _pngs(all_styles(plain, lines))
    return steps


def encode_png(image: np.ndarray) -> bytes:
    """Deterministic PNG bytes of a uint8 RGB image (size x size x 3): fixed compression
    level, no optimisation pass, no metadata. An image whose three channels are equal (Lineart)
    is stored as 8-bit grey, a third of the data; decoding with ``.convert("RGB")`` gives the
    same pixels back."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    grey = (image[..., 0] == image[..., 1]).all() and (image[..., 1] == image[..., 2]).all()
    pil = Image.fromarray(image[..., 0], mode="L") if grey else Image.fromarray(image, mode="RGB")
    buffer = io.BytesIO()
    pil.save(buffer, format="PNG", optimize=False, compress_level=PNG_COMPRESS_LEVEL)
    return buffer.getvalue()
