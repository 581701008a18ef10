"""Private helpers for the fragment generators: closed base shapes and fracture functions.

Base shapes (:data:`BASE_SHAPES`, each ``make(rng) -> Manifold``, one closed watertight body
in metres, z up) are built with manifold3d: revolved profiles for the vessels (mug, bowl,
vase, wine glass, teacup, plate), a revolved circle or band for the ring, extruded outlines
for the mirror and the cookie, and small unions of primitives for the spoon, teapot and
statue. Thin-walled vessels get their wall as the silhouette minus its inward offset, so the
wall has the same thickness everywhere, the floor possibly thicker.

Fracture (:func:`fracture`) breaks a shape into 2-8 pieces (count drawn from the rng) with
plane cuts (:func:`plane_fracture`, manifold ``split_by_plane``) or Voronoi cells
(:func:`voronoi_fracture`, each cell the half-space intersection of a box, so the cells tile
space and the pieces partition the shape exactly). Disconnected results are split into
their connected bodies, each a piece of its own; a cut (plane) or a set of seeds (Voronoi)
is redrawn when a piece is under :data:`MIN_SHARE` / n of the shape's volume or the bodies
would not come to exactly the drawn count n.
Neighbouring pieces share their cut faces, so every piece touches the rest, also for thin
walls.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import trimesh
from manifold3d import CrossSection, JoinType, Manifold
from scipy.interpolate import PchipInterpolator

from assemlm.assets.procedural.base import GeneratorError
from assemlm.assets.procedural.shapes import box, to_trimesh

#: Segments around the axis of revolved shapes.
REVOLVE_SEGMENTS = 64
#: Points along a smooth profile curve.
PROFILE_POINTS = 24
#: Segments of the round joins of wall offsets and of small round details.
DETAIL_SEGMENTS = 32
#: Offsets leave near-duplicate vertices (degenerate triangles); vertices closer than this
#: (m) to the line through their neighbours are dropped after every offset.
SIMPLIFY_EPS = 1e-6
#: Booleans leave sliver triangles (near-duplicate vertices) where surfaces of different
#: solids meet. Every shape and piece is simplified at this share of the shape's longest
#: side (:func:`clean`): trimesh's degenerate-face height (``tol.merge``, 1e-8) in the
#: canonical frame, where the longest side is 1.
CLEAN_TOL = 1e-8
#: Piece counts.
MIN_PIECES, MAX_PIECES = 2, 8
#: Smallest piece, as a share of the shape's volume, times the drawn piece count n (a piece
#: is at least MIN_SHARE / n of the shape: 15 % for 2 pieces, 3.75 % for 8).
MIN_SHARE = 0.3
#: Fracture draws before giving up (GeneratorError).
MAX_TRIES = 60
#: Share of plane fractures (the rest are Voronoi).
PLANE_SHARE = 0.35
#: A shape whose thinnest bounding-box side is under this share of its longest is a slab:
#: its cuts run through the thickness (no delaminating cuts).
SLAB_RATIO = 0.35

ShapeFn = Callable[[np.random.Generator], Manifold]


# ----------------------------------------------------------------------------- profiles
def smooth_profile(control: Sequence[Sequence[float]], points: int = PROFILE_POINTS) -> np.ndarray:
    """A smooth monotone-preserving curve ``(points, 2)`` of (r, z) through ``control``
    points, parametrised by chord length (PCHIP, no overshoot)."""
    control = np.asarray(control, dtype=np.float64)
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(control, axis=0), axis=1))])
    t = np.linspace(0.0, chord[-1], points)
    return np.stack([PchipInterpolator(chord, control[:, k])(t) for k in range(2)], axis=1)


def silhouette(outline: np.ndarray) -> CrossSection:
    """The solid region of revolution bounded by ``outline`` ((r, z) rows from the bottom up,
    r > 0), mirrored to -r so offsets do not see the axis as an edge."""
    right = [tuple(p) for p in outline]
    left = [(-r, z) for r, z in reversed(right)]
    return CrossSection([np.array(right + left)])


def offset(section: CrossSection, delta: float) -> CrossSection:
    """``section`` grown by ``delta`` (m; negative shrinks) with round joins, cleaned of the
    near-duplicate vertices offsets leave."""
    grown = section.offset(delta, JoinType.Round, circular_segments=DETAIL_SEGMENTS)
    return grown.simplify(SIMPLIFY_EPS)


def vessel_sections(outline: np.ndarray, wall: float, floor: float) -> tuple[CrossSection, CrossSection]:
    """(wall, cavity) sections of an open vessel whose outer surface follows ``outline``
    ((r, z) from the foot to the rim, metres): the wall is ``wall`` thick (inward offset of
    the silhouette), the floor ``max(wall, floor)``; the rim is cut flat at the last point's
    z. The cavity reaches above the rim (it is open)."""
    rim_z = float(outline[-1, 1])
    # straight up past the rim, so the cavity opens even where the rim is nearly horizontal
    extended = np.vstack([outline, outline[-1] + (0.0, 4 * wall)])
    full = silhouette(extended)
    cavity = offset(full, -wall)
    z_lo = float(outline[0, 1]) + floor
    cavity = cavity ^ _half_plane_above(z_lo)
    solid = full ^ _half_plane_below(rim_z)
    return solid - cavity, cavity


def _half_plane_above(z: float) -> CrossSection:
    return CrossSection.square((20.0, 20.0)).translate((-10.0, z))


def _half_plane_below(z: float) -> CrossSection:
    return CrossSection.square((20.0, 20.0)).translate((-10.0, z - 20.0))


def revolve(section: CrossSection) -> Manifold:
    """A section in the (r, z) plane revolved about z (only its r >= 0 half counts)."""
    return Manifold.revolve(section, circular_segments=REVOLVE_SEGMENTS)


def loop_handle(centre_x: float, centre_z: float, radius: float, tube: float) -> Manifold:
    """A torus in the xz plane (axis along y) centred at (``centre_x``, 0, ``centre_z``):
    the raw loop a cup handle is cut from (metres)."""
    ring = CrossSection.circle(tube, DETAIL_SEGMENTS).translate((radius, 0.0))
    torus = Manifold.revolve(ring, circular_segments=REVOLVE_SEGMENTS // 2)
    return torus.rotate((90.0, 0.0, 0.0)).translate((centre_x, 0.0, centre_z))


def ellipsoid(a: float, b: float, c: float, segments: int = DETAIL_SEGMENTS) -> Manifold:
    """Ellipsoid with semi-axes ``a``, ``b``, ``c`` (m) centred at the origin."""
    return Manifold.sphere(1.0, segments).scale((a, b, c))


def rod(start: Sequence[float], end: Sequence[float], r_start: float, r_end: float) -> Manifold:
    """A (tapered) cylinder from ``start`` to ``end`` (m) with end radii ``r_start``, ``r_end``."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    axis = end - start
    length = float(np.linalg.norm(axis))
    solid = Manifold.cylinder(length, r_start, r_end, DETAIL_SEGMENTS)
    unit = axis / length
    tilt = float(np.degrees(np.arccos(np.clip(unit[2], -1.0, 1.0))))
    heading = float(np.degrees(np.arctan2(unit[1], unit[0])))
    return solid.rotate((0.0, tilt, 0.0)).rotate((0.0, 0.0, heading)).translate(tuple(start))


# ----------------------------------------------------------------------------- base shapes
def _with_handle(
    rng: np.random.Generator,
    body: Manifold,
    cavity: CrossSection,
    outline: np.ndarray,
    height_share: tuple[float, float],
    size: float,
) -> Manifold:
    """``body`` with a loop handle on +x: a torus arc of major radius ``size`` (m, at most
    38 % of the vessel's height) around a height drawn in ``height_share`` of the vessel's
    height, minus the cavity, fused with the wall."""
    z_top = float(outline[-1, 1])
    z_c = rng.uniform(*height_share) * z_top
    size = min(size, 0.38 * z_top)  # the loop stays between the floor and the rim
    r_wall = float(np.interp(z_c, outline[:, 1], outline[:, 0]))
    tube = rng.uniform(0.14, 0.22) * size
    loop = loop_handle(r_wall + 0.35 * size, z_c, size, tube)
    return body + (loop - revolve(cavity))


def mug(rng: np.random.Generator) -> Manifold:
    """A mug: radius 3.5-5 cm, 8-12 cm tall, wall 3-6 mm, floor 5-10 mm, loop handle."""
    radius, height = rng.uniform(0.035, 0.05), rng.uniform(0.08, 0.12)
    wall, floor = rng.uniform(0.003, 0.006), rng.uniform(0.005, 0.01)
    top = radius * rng.uniform(0.95, 1.08)
    outline = np.array([(radius * 0.9, 0.0), (radius, 0.008), (top, height)])
    section, cavity = vessel_sections(outline, wall, floor)
    return _with_handle(rng, revolve(section), cavity, outline, (0.48, 0.52), rng.uniform(0.025, 0.035))


def teacup(rng: np.random.Generator) -> Manifold:
    """A flared teacup: foot radius 2.2-3 cm, rim radius 4-5.5 cm, 5-7 cm tall, wall
    2.5-4 mm, small loop handle."""
    foot, rim = rng.uniform(0.022, 0.03), rng.uniform(0.04, 0.055)
    height = rng.uniform(0.05, 0.07)
    wall = rng.uniform(0.0025, 0.004)
    outline = smooth_profile([(foot, 0.0), (foot + 0.35 * (rim - foot), 0.3 * height), (rim, height)])
    section, cavity = vessel_sections(outline, wall, wall * 1.5)
    return _with_handle(rng, revolve(section), cavity, outline, (0.48, 0.52), rng.uniform(0.015, 0.02))


def bowl(rng: np.random.Generator) -> Manifold:
    """A bowl: rim radius 7-13 cm, 5-10 cm tall, foot radius 35-50 % of the rim, wall
    4-8 mm."""
    rim, height = rng.uniform(0.07, 0.13), rng.uniform(0.05, 0.10)
    foot = rim * rng.uniform(0.35, 0.5)
    wall = rng.uniform(0.004, 0.008)
    angle = np.linspace(0.0, np.pi / 2, PROFILE_POINTS)
    outline = np.stack([foot + (rim - foot) * np.sin(angle), height * (1 - np.cos(angle))], axis=1)
    return revolve(vessel_sections(outline, wall, wall)[0])


def plate(rng: np.random.Generator) -> Manifold:
    """A plate: radius 10-15 cm, 1.5-3 cm tall, flat centre 55-70 % of the radius, wall
    4-6 mm."""
    radius, height = rng.uniform(0.10, 0.15), rng.uniform(0.015, 0.03)
    flat = radius * rng.uniform(0.55, 0.7)
    wall = rng.uniform(0.004, 0.006)
    outline = smooth_profile([(flat, 0.0), (flat + 0.5 * (radius - flat), 0.6 * height), (radius, height)])
    return revolve(vessel_sections(outline, wall, wall)[0])


def vase(rng: np.random.Generator) -> Manifold:
    """A vase: 20-40 cm tall, belly radius 6-12 cm, neck 35-55 % of the belly, flared lip,
    wall 4-8 mm, floor 8-15 mm."""
    height, belly = rng.uniform(0.2, 0.4), rng.uniform(0.06, 0.12)
    base = belly * rng.uniform(0.5, 0.8)
    neck = belly * rng.uniform(0.35, 0.55)
    lip = neck * rng.uniform(1.1, 1.4)
    belly_z = rng.uniform(0.3, 0.5)
    outline = smooth_profile([(base, 0.0), (belly, belly_z * height), (neck, 0.82 * height), (lip, height)], points=32)
    wall, floor = rng.uniform(0.004, 0.008), rng.uniform(0.008, 0.015)
    return revolve(vessel_sections(outline, wall, floor)[0])


def wine_glass(rng: np.random.Generator) -> Manifold:
    """A wine glass: foot radius 3-4.5 cm (4-7 mm thick), stem radius 4-6 mm and 6-10 cm
    long, bowl 7-10 cm tall with rim radius 3.5-4.5 cm, wall 2-3 mm."""
    foot_r, foot_t = rng.uniform(0.03, 0.045), rng.uniform(0.004, 0.007)
    stem_r, stem_h = rng.uniform(0.004, 0.006), rng.uniform(0.06, 0.10)
    bowl_h, rim = rng.uniform(0.07, 0.10), rng.uniform(0.035, 0.045)
    wall = rng.uniform(0.002, 0.003)
    z0 = foot_t + stem_h
    outline = smooth_profile([(2.0 * stem_r, z0), (rim * 1.1, z0 + 0.55 * bowl_h), (rim, z0 + bowl_h)])
    cup, _ = vessel_sections(outline, wall, 3 * wall)
    overlap = 2 * wall  # the stem reaches into the bowl's floor
    foot = CrossSection.square((2 * foot_r, foot_t)).translate((-foot_r, 0.0))
    stem = CrossSection.square((2 * stem_r, stem_h + overlap))
    stem = stem.translate((-stem_r, foot_t - overlap / 2))
    return revolve(cup + stem + foot)


def ring(rng: np.random.Generator) -> Manifold:
    """A finger ring: inner radius 8-12 mm; a round wire (radius 1.5-3 mm) or a flat band
    (3-8 mm wide, 1.5-2.5 mm thick, rounded edges)."""
    inner = rng.uniform(0.008, 0.012)
    if rng.random() < 0.5:
        wire = rng.uniform(0.0015, 0.003)
        section = CrossSection.circle(wire, DETAIL_SEGMENTS).translate((inner + wire, 0.0))
    else:
        width, thickness = rng.uniform(0.003, 0.008), rng.uniform(0.0015, 0.0025)
        corner = 0.4 * thickness
        core = CrossSection.square((thickness - 2 * corner, width - 2 * corner), center=True)
        section = offset(core, corner).translate((inner + thickness / 2, 0.0))
    return revolve(section)


def mirror(rng: np.random.Generator) -> Manifold:
    """A hand or wall mirror lying flat: an ellipse or rounded rectangle 20-50 cm by 30-70 cm,
    4-8 mm thick, half the time with a raised frame (1-3 cm wide, 3-6 mm higher: the glass
    is a pocket cut into a thicker slab, so no faces coincide)."""
    width, length = rng.uniform(0.2, 0.5), rng.uniform(0.3, 0.7)
    thickness = rng.uniform(0.004, 0.008)
    if rng.random() < 0.5:
        outline = CrossSection.circle(1.0, 2 * REVOLVE_SEGMENTS).scale((width / 2, length / 2))
    else:
        corner = rng.uniform(0.01, 0.06)
        core = CrossSection.square((width - 2 * corner, length - 2 * corner), center=True)
        outline = offset(core, corner)
    if rng.random() < 0.5:
        return Manifold.extrude(outline, thickness)
    frame_w, frame_h = rng.uniform(0.01, 0.03), rng.uniform(0.003, 0.006)
    pocket = Manifold.extrude(offset(outline, -frame_w), 2 * frame_h)
    pocket = pocket.translate((0.0, 0.0, thickness))
    return Manifold.extrude(outline, thickness + frame_h) - pocket


def cookie(rng: np.random.Generator) -> Manifold:
    """A cookie: radius 3-5 cm with a scalloped (6-12 lobes, 0-6 % deep) or round edge,
    6-12 mm thick, its top edge bevelled by 2-6 %."""
    radius, thickness = rng.uniform(0.03, 0.05), rng.uniform(0.006, 0.012)
    lobes, depth = int(rng.integers(6, 13)), rng.uniform(0.0, 0.06)
    theta = np.linspace(0.0, 2 * np.pi, 4 * REVOLVE_SEGMENTS, endpoint=False)
    r = radius * (1 + depth * np.cos(lobes * theta))
    outline = CrossSection([np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)])
    bevel = 1 - rng.uniform(0.02, 0.06)
    return Manifold.extrude(outline, thickness, scale_top=(bevel, bevel))


def spoon(rng: np.random.Generator) -> Manifold:
    """A spoon: an ellipsoidal bowl 4-6 cm long, 2.8-4 cm wide, 8-12 mm deep, shell 1.5-2.5
    mm, and a tapering handle 12-16 cm long, 2.5-4 mm thick, tilted up by 5-15 degrees."""
    a, b, c = rng.uniform(0.02, 0.03), rng.uniform(0.014, 0.02), rng.uniform(0.008, 0.012)
    shell = rng.uniform(0.0015, 0.0025)
    outer = ellipsoid(a, b, c).trim_by_plane((0.0, 0.0, -1.0), 0.0)  # the half below z = 0
    dish = outer - ellipsoid(a - shell, b - shell, c - shell)
    length, thickness = rng.uniform(0.12, 0.16), rng.uniform(0.0025, 0.004)
    neck, end = rng.uniform(0.006, 0.009), rng.uniform(0.012, 0.018)
    x0 = a - 0.8 * shell  # the handle starts inside the bowl's wall
    blade = CrossSection([np.array([(0.0, -neck / 2), (length, -end / 2), (length, end / 2), (0.0, neck / 2)])])
    blade = blade + CrossSection.circle(end / 2, DETAIL_SEGMENTS).translate((length, 0.0))
    handle = Manifold.extrude(blade, thickness).translate((0.0, 0.0, -thickness))
    handle = handle.rotate((0.0, -rng.uniform(5.0, 15.0), 0.0)).translate((x0, 0.0, 0.0))
    return dish + handle


def teapot(rng: np.random.Generator) -> Manifold:
    """A solid teapot: body radius 6-9 cm, 10-14 cm tall, a lid disc and knob on top, a
    tapered spout (9-13 cm) on +x, a loop handle on -x."""
    radius, height = rng.uniform(0.06, 0.09), rng.uniform(0.10, 0.14)
    top = radius * rng.uniform(0.45, 0.6)
    outline = smooth_profile([(radius * 0.7, 0.0), (radius, 0.45 * height), (top, height)])
    body_section = silhouette(outline)
    lid_r, lid_t = top * 0.9, rng.uniform(0.006, 0.012)
    knob_r = rng.uniform(0.008, 0.012)
    lid = CrossSection.square((2 * lid_r, lid_t + 0.002)).translate((-lid_r, height - 0.002))
    knob = CrossSection.circle(knob_r, DETAIL_SEGMENTS)
    knob = knob.translate((0.0, height + lid_t + 0.6 * knob_r))
    body = revolve(body_section + lid + knob)
    spout_len = rng.uniform(0.09, 0.13)
    angle = np.radians(rng.uniform(35.0, 55.0))  # from the horizontal
    start = np.array([0.5 * radius, 0.0, 0.35 * height])
    end = start + spout_len * np.array([np.cos(angle), 0.0, np.sin(angle)])
    spout = rod(start, end, rng.uniform(0.012, 0.018), rng.uniform(0.005, 0.008))
    size = rng.uniform(0.035, 0.05)
    handle = loop_handle(-radius - 0.3 * size, 0.55 * height, size, rng.uniform(0.006, 0.009))
    return body + spout + handle


def statue(rng: np.random.Generator) -> Manifold:
    """A small statue on a square plinth (8-15 cm wide, 3-6 cm tall): a standing figure
    (legs, torso, arms, head; 20-35 cm overall) or a bust (neck and head on a chest)."""
    width, plinth_h = rng.uniform(0.08, 0.15), rng.uniform(0.03, 0.06)
    solid = box((-width / 2, -width / 2, 0.0), (width / 2, width / 2, plinth_h))
    if rng.random() < 0.6:
        return solid + _figure(rng, width, plinth_h)
    return solid + _bust(rng, width, plinth_h)


def _figure(rng: np.random.Generator, width: float, base: float) -> Manifold:
    """A standing figure on the plinth top at ``z = base``; parts overlap so they fuse."""
    scale = rng.uniform(0.6, 1.0) * width
    leg_len, torso_h = rng.uniform(1.0, 1.4) * scale, rng.uniform(0.9, 1.2) * scale
    hip = base + leg_len
    leg_r, gap = 0.09 * scale, 0.12 * scale
    legs = [
        rod((s * gap, 0.0, base - 0.002), (s * 0.6 * gap, 0.0, hip + 0.1 * scale), leg_r, leg_r * 0.9)
        for s in (-1.0, 1.0)
    ]
    torso = ellipsoid(0.3 * scale, 0.18 * scale, torso_h / 2)
    torso = torso.translate((0.0, 0.0, hip + torso_h / 2))
    shoulder = hip + 0.85 * torso_h
    swing = rng.uniform(-0.3, 0.3, size=2) * scale
    arms = [
        rod(
            (s * 0.15 * scale, 0.0, shoulder),
            (s * 0.42 * scale, swing[k], shoulder - 0.8 * torso_h),
            0.07 * scale,
            0.06 * scale,
        )
        for k, s in enumerate((-1.0, 1.0))
    ]
    head_r = rng.uniform(0.18, 0.24) * scale
    head = Manifold.sphere(head_r, DETAIL_SEGMENTS)
    head = head.translate((0.0, 0.0, hip + torso_h + 0.8 * head_r))
    figure = torso + head
    for part in legs + arms:
        figure = figure + part
    return figure


def _bust(rng: np.random.Generator, width: float, base: float) -> Manifold:
    """A bust on the plinth top at ``z = base``: chest, neck and head, fused."""
    chest_w, chest_h = rng.uniform(0.35, 0.45) * width, rng.uniform(0.5, 0.8) * width
    chest = ellipsoid(chest_w, 0.6 * chest_w, chest_h).trim_by_plane((0.0, 0.0, 1.0), 0.0)
    chest = chest.translate((0.0, 0.0, base - 0.002))
    neck_r = 0.25 * chest_w
    top = base + chest_h * 0.95
    neck_top = top + 0.3 * chest_h
    neck = rod((0.0, 0.0, top - 0.2 * chest_h), (0.0, 0.0, neck_top), neck_r, neck_r * 0.9)
    head_r = rng.uniform(0.55, 0.7) * chest_w
    head = ellipsoid(head_r * 0.85, head_r * 0.95, head_r)
    head = head.translate((0.0, 0.0, neck_top + 0.8 * head_r))
    return chest + neck + head


BASE_SHAPES: dict[str, ShapeFn] = {
    "bowl": bowl,
    "cookie": cookie,
    "mirror": mirror,
    "mug": mug,
    "plate": plate,
    "ring": ring,
    "spoon": spoon,
    "statue": statue,
    "teacup": teacup,
    "teapot": teapot,
    "vase": vase,
    "wine_glass": wine_glass,
}


def longest_side(solid: Manifold) -> float:
    """The longest side (m) of the solid's bounding box."""
    lo, hi = _bounds(solid)
    return float((hi - lo).max())


def clean(solid: Manifold, size: float) -> Manifold:
    """``solid`` as one original mesh, simplified at :data:`CLEAN_TOL` * ``size`` (m): the
    sliver triangles booleans leave are collapsed (trimesh would drop them as degenerate
    faces and leave holes). Surfaces move by less than that tolerance."""
    return solid.as_original().simplify(CLEAN_TOL * size)


def make_shape(name: str, rng: np.random.Generator) -> Manifold:
    """Base shape ``name`` drawn from ``rng``, cleaned (:func:`clean`); raises
    :class:`GeneratorError` unless it is one closed body."""
    shape = BASE_SHAPES[name](rng)
    count = len(shape.decompose())
    if shape.is_empty() or count != 1:
        raise GeneratorError(f"base shape {name!r} is not one closed body ({count} bodies)")
    return clean(shape, longest_side(shape))


# ----------------------------------------------------------------------------- fracture
def _bounds(solid: Manifold) -> tuple[np.ndarray, np.ndarray]:
    bounds = np.asarray(solid.bounding_box(), dtype=np.float64)
    return bounds[:3], bounds[3:]


def slab_axis(shape: Manifold) -> int | None:
    """The thin axis of a slab-like shape (thinnest box side < :data:`SLAB_RATIO` of the
    longest), else ``None``."""
    lo, hi = _bounds(shape)
    extent = hi - lo
    axis = int(np.argmin(extent))
    return axis if extent[axis] < SLAB_RATIO * extent.max() else None


def bodies(pieces: Sequence[Manifold]) -> list[Manifold]:
    """Every connected body of every piece, in order."""
    return [body for piece in pieces for body in piece.decompose()]


def _random_plane(piece: Manifold, rng: np.random.Generator, thin: int | None) -> tuple[np.ndarray, float]:
    """A random plane (unit normal, offset) through a point near the piece's box centre; for
    a slab its normal mostly lies in the slab's plane (cuts run through the thickness)."""
    normal = rng.normal(size=3)
    if thin is not None:
        normal[thin] *= 0.15
    normal /= np.linalg.norm(normal)
    lo, hi = _bounds(piece)
    point = (lo + hi) / 2 + rng.uniform(-0.2, 0.2, size=3) * (hi - lo)
    return normal, float(normal @ point)


def plane_fracture(shape: Manifold, n: int, rng: np.random.Generator, min_volume: float) -> list[Manifold] | None:
    """Split the largest piece by random planes until there are ``n`` pieces; a cut that
    leaves a body under ``min_volume`` (m^3) or more than ``n`` bodies is redrawn. ``None``
    when no valid cut is found in :data:`MAX_TRIES` draws."""
    thin = slab_axis(shape)
    pieces = [shape]
    while len(pieces) < n:
        largest = int(np.argmax([p.volume() for p in pieces]))
        for _ in range(MAX_TRIES):
            normal, offset = _random_plane(pieces[largest], rng, thin)
            halves = bodies(pieces[largest].split_by_plane(tuple(normal), offset))
            if len(pieces) - 1 + len(halves) <= n and min(h.volume() for h in halves) >= min_volume:
                break
        else:
            return None
        pieces[largest : largest + 1] = halves
    return pieces


def voronoi_seeds(shape: Manifold, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` seed points (m): random points on the shape's surface (so every cell holds
    material); for a slab, moved onto its mid-plane so cells split it through the thickness."""
    points, _ = trimesh.sample.sample_surface(to_trimesh(shape), n, seed=int(rng.integers(2**31)))
    points = np.asarray(points, dtype=np.float64)
    thin = slab_axis(shape)
    if thin is not None:
        lo, hi = _bounds(shape)
        points[:, thin] = (lo[thin] + hi[thin]) / 2
    return points


def voronoi_cells(seeds: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[Manifold]:
    """The Voronoi cells of ``seeds`` inside the box ``lo`` .. ``hi`` (m), each the box cut
    by the bisector half-spaces; the two sides of a bisector use the same plane (one
    normal, negated), so the cells tile the box."""
    container = box(lo, hi)
    cells = []
    for i in range(len(seeds)):
        cell = container
        for j in range(len(seeds)):
            if j == i:
                continue
            a, b = (i, j) if i < j else (j, i)
            normal = seeds[a] - seeds[b]
            normal = normal / np.linalg.norm(normal)
            offset = float(normal @ (seeds[a] + seeds[b]) / 2)
            sign = 1.0 if i == a else -1.0  # keep the side of seed i
            cell = cell.trim_by_plane(tuple(sign * normal), sign * offset)
        cells.append(cell)
    return cells


def voronoi_fracture(shape: Manifold, n: int, rng: np.random.Generator, min_volume: float) -> list[Manifold] | None:
    """Intersect the shape with the Voronoi cells of ``n`` seeds; redraw the seeds while a
    body is under ``min_volume`` (m^3) or the bodies are not exactly ``n``. ``None`` after
    :data:`MAX_TRIES` draws."""
    lo, hi = _bounds(shape)
    margin = 0.05 * (hi - lo).max()
    for _ in range(MAX_TRIES):
        seeds = voronoi_seeds(shape, n, rng)
        if len(np.unique(seeds, axis=0)) < n:
            continue
        cells = voronoi_cells(seeds, lo - margin, hi + margin)
        pieces = bodies([shape ^ cell for cell in cells])
        if len(pieces) == n and min(p.volume() for p in pieces) >= min_volume:
            return pieces
    return None


def fracture(shape: Manifold, rng: np.random.Generator) -> list[Manifold]:
    """Break ``shape`` into n pieces (n drawn in 2..8), each one connected body of at least
    :data:`MIN_SHARE` / n of its volume, that partition it exactly (each piece cleaned with
    :func:`clean`). Plane cuts with
    probability :data:`PLANE_SHARE`, else Voronoi cells; falls back to the other method, and
    raises :class:`GeneratorError` when both fail."""
    n = int(rng.integers(MIN_PIECES, MAX_PIECES + 1))
    min_volume = MIN_SHARE / n * shape.volume()
    methods = [plane_fracture, voronoi_fracture]
    if rng.random() >= PLANE_SHARE:
        methods.reverse()
    size = longest_side(shape)
    for method in methods:
        pieces = method(shape, n, rng, min_volume)
        if pieces is not None:
            return [clean(piece, size) for piece in pieces]
    raise GeneratorError(f"no fracture into {n} pieces found")
