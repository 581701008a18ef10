"""Manual-style images of assembly states: a CPU, in-process renderer (DESIGN 7).

One :class:`ManualCamera` per object (three-quarter view from above, framing the whole
ASSEMBLED object with a margin, the same for every state), one :func:`render_state` per
assembly state (colour, depth, per-pixel part ids) through pybullet's TinyRenderer in a
headless ``DIRECT`` client, and three styles built from that one render:

- :func:`freestyle`: shaded parts plus black feature lines (silhouettes and part boundaries
  from segmentation jumps, creases from depth jumps and from normals computed from the depth
  buffer);
- :func:`non_freestyle`: the shaded parts only;
- :func:`lineart`: the same black lines on white, no shading.

The new part of a state is drawn in a saturated accent colour, earlier parts in soft,
near-grey tints. :func:`encode_png` gives deterministic PNG bytes; rendering is
deterministic too (same inputs, byte-identical PNGs).
"""

from __future__ import annotations

import hashlib
import io
import math
import threading
from dataclasses import dataclass

import numpy as np
import pybullet as p
import trimesh
from PIL import Image

#: Accent colour of the new part (saturated orange), RGB in [0, 1].
ACCENT_RGB = (0.95, 0.42, 0.08)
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
#: image left free around the object).
AZIMUTH_DEG = 40.0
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


@dataclass(frozen=True)
class StateRender:
    """One rendered assembly state: ``rgb`` (size x size x 3 uint8, white background),
    ``depth`` (size x size float32 camera distance along the view axis, ``inf`` on the
    background), ``segmentation`` (size x size int32 part index, -1 on the background),
    and what was rendered."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    camera: ManualCamera
    present: tuple[int, ...]
    new_part: int | None

    @property
    def size(self) -> int:
        return int(self.rgb.shape[0])


class _Renderer:
    """The process's pybullet client, with the visual shapes of the last object cached."""

    def __init__(self) -> None:
        self.client = p.connect(p.DIRECT)
        self.key: tuple | None = None
        self.shapes: dict[tuple[int, bool], int] = {}
        self.meshes: list[tuple[np.ndarray, np.ndarray]] = []

    def set_object(self, meshes: list[trimesh.Trimesh]) -> None:
        digest = hashlib.sha1()
        for m in meshes:
            digest.update(np.ascontiguousarray(m.vertices, dtype=np.float64).tobytes())
            digest.update(np.ascontiguousarray(m.faces, dtype=np.int64).tobytes())
            digest.update(b"|")
        key = (len(meshes), digest.hexdigest())
        if key == self.key:
            return
        p.resetSimulation(physicsClientId=self.client)
        self.key, self.shapes = key, {}
        self.meshes = []
        for m in meshes:
            # Unshared vertices with face normals: flat-shaded faces, crisp box edges.
            tris = np.asarray(m.vertices, float)[np.asarray(m.faces)].reshape(-1, 3)
            normals = np.repeat(np.asarray(m.face_normals, float), 3, axis=0)
            self.meshes.append((tris, normals))

    def shape(self, part: int, accent: bool) -> int:
        key = (part, accent)
        if key not in self.shapes:
            tris, normals = self.meshes[part]
            rgb = ACCENT_RGB if accent else PART_RGBS[part % len(PART_RGBS)]
            self.shapes[key] = p.createVisualShape(
                p.GEOM_MESH,
                vertices=tris.tolist(),
                indices=list(range(len(tris))),
                normals=normals.tolist(),
                rgbaColor=[*rgb, 1.0],
                physicsClientId=self.client,
            )
        return self.shapes[key]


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
    ``new_part`` (one of them, or ``None``) highlighted."""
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
            shape = renderer.shape(part, part == new_part)
            body = p.createMultiBody(baseVisualShapeIndex=shape, physicsClientId=client)
            bodies[body] = part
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
    depth_buffer = np.asarray(depth_buffer, dtype=np.float64).reshape(size, size)
    seg_raw = np.asarray(seg_raw).reshape(size, size).astype(np.int64)
    lut_ids = np.array(sorted(bodies), dtype=np.int64)
    segmentation = np.full((size, size), -1, dtype=np.int32)
    if len(lut_ids):
        lut = np.full(int(lut_ids.max()) + 2, -1, dtype=np.int32)
        lut[lut_ids] = [bodies[b] for b in lut_ids]
        valid = seg_raw >= 0
        segmentation[valid] = lut[np.clip(seg_raw[valid], 0, len(lut) - 1)]
    foreground = segmentation >= 0
    near, far = camera.near, camera.far
    depth = (far * near / (far - (far - near) * depth_buffer)).astype(np.float32)
    depth[~foreground] = np.inf
    rgb = np.full((size, size, 3), BACKGROUND, dtype=np.uint8)
    # Never pure black on the parts: black is reserved for lines.
    rgb[foreground] = np.maximum(rgba[foreground, :3], 16)
    return StateRender(rgb, depth, segmentation, camera, tuple(sorted(set(present))), new_part)


def _normals_from_depth(r: StateRender) -> np.ndarray:
    """Camera-space unit normals (size x size x 3) from the depth buffer (central
    differences of the unprojected points; meaningless on the background)."""
    size = r.size
    tan_half = math.tan(math.radians(r.camera.fov_deg) / 2.0)
    centres = ((np.arange(size) + 0.5) / size * 2.0 - 1.0).astype(np.float32)
    z = np.where(np.isfinite(r.depth), r.depth, np.float32(0.0)).astype(np.float32)
    x = centres[None, :] * np.float32(tan_half) * z
    y = -centres[:, None] * np.float32(tan_half) * z
    points = np.stack([x, y, -z], axis=-1)
    du = np.gradient(points, axis=1)
    dv = np.gradient(points, axis=0)
    normals = np.cross(dv, du)
    norm = np.linalg.norm(normals, axis=-1, keepdims=True)
    return normals / np.maximum(norm, np.float32(1e-12))


def _shift(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """``a`` moved so that out[y, x] = a[y + dy, x + dx] (``fill`` outside)."""
    out = np.full_like(a, fill)
    h, w = a.shape[:2]
    ys, yd = (slice(dy, h), slice(0, h - dy)) if dy >= 0 else (slice(0, h + dy), slice(-dy, h))
    xs, xd = (slice(dx, w), slice(0, w - dx)) if dx >= 0 else (slice(0, w + dx), slice(-dx, w))
    out[yd, xd] = a[ys, xs]
    return out


def feature_lines(r: StateRender) -> np.ndarray:
    """Boolean line mask (size x size): silhouettes and part boundaries (segmentation
    changes, drawn on the nearer side), depth jumps inside a part and creases (depth-buffer
    normals of the pixels either side more than ``CREASE_DEG`` apart)."""
    seg, depth = r.segmentation, r.depth
    foreground = seg >= 0
    size = r.size
    footprint = 2.0 * math.tan(math.radians(r.camera.fov_deg) / 2.0) / size
    normals = _normals_from_depth(r)
    cos_crease = math.cos(math.radians(CREASE_DEG))
    lines = np.zeros_like(foreground)
    for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0)):
        seg_n = _shift(seg, dy, dx, -1)
        depth_n = _shift(depth, dy, dx, np.inf)
        # Boundaries: this pixel is foreground and nearer than a differently labelled one.
        lines |= foreground & (seg_n != seg) & (depth <= depth_n)
        same = foreground & (seg_n == seg)
        with np.errstate(invalid="ignore"):
            jump = np.abs(depth_n - depth) > DEPTH_JUMP_PIXELS * footprint * depth
        lines |= same & jump & (depth < depth_n)
    # Creases: compare the normals either side of each pixel (skips the mixed normal
    # of a pixel that straddles the crease).
    for dy, dx in ((0, 1), (1, 0)):
        seg_a, seg_b = _shift(seg, dy, dx, -1), _shift(seg, -dy, -dx, -1)
        n_a, n_b = _shift(normals, dy, dx, 0.0), _shift(normals, -dy, -dx, 0.0)
        d_a, d_b = _shift(depth, dy, dx, np.inf), _shift(depth, -dy, -dx, np.inf)
        with np.errstate(invalid="ignore"):
            smooth = (np.abs(d_a - depth) < DEPTH_JUMP_PIXELS * footprint * depth) & (
                np.abs(d_b - depth) < DEPTH_JUMP_PIXELS * footprint * depth
            )
        ok = foreground & (seg_a == seg) & (seg_b == seg) & smooth
        lines |= ok & (np.einsum("ijk,ijk->ij", n_a, n_b) < cos_crease)
    grow = size // 400
    for _ in range(grow):
        lines = lines | _shift(lines, 0, 1, False) | _shift(lines, 1, 0, False)
    return lines


def non_freestyle(r: StateRender) -> np.ndarray:
    """Shaded parts on white, no lines (size x size x 3 uint8)."""
    return r.rgb.copy()


def freestyle(r: StateRender, lines: np.ndarray | None = None) -> np.ndarray:
    """Shaded parts on white with black feature lines (size x size x 3 uint8)."""
    mask = feature_lines(r) if lines is None else lines
    image = r.rgb.copy()
    image[mask] = LINE
    return image


def lineart(r: StateRender, lines: np.ndarray | None = None) -> np.ndarray:
    """Black feature lines on white, no shading (size x size x 3 uint8, only 0 and 255)."""
    mask = feature_lines(r) if lines is None else lines
    image = np.full((r.size, r.size, 3), BACKGROUND, dtype=np.uint8)
    image[mask] = LINE
    return image


def all_styles(r: StateRender) -> dict[str, np.ndarray]:
    """The three styles of one render, computing the line mask once."""
    lines = feature_lines(r)
    return {
        "freestyle": freestyle(r, lines),
        "non_freestyle": non_freestyle(r),
        "lineart": lineart(r, lines),
    }


def encode_png(image: np.ndarray) -> bytes:
    """Deterministic PNG bytes of a uint8 RGB image (size x size x 3): fixed compression
    level, no optimisation pass, no metadata."""
    pil = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8), mode="RGB")
    buffer = io.BytesIO()
    pil.save(buffer, format="PNG", optimize=False, compress_level=PNG_COMPRESS_LEVEL)
    return buffer.getvalue()
