"""Shared solids and fit descriptions for the daily-object generators (AssemBench daily set).

Everything is in METRES, z up. 2D sections live in an ``(r, z)`` (or ``(u, v)``) plane and are
manifold3d ``CrossSection`` objects; solids are manifold3d ``Manifold`` objects (exact,
watertight booleans), converted with :func:`~assemlm.assets.procedural.shapes.to_trimesh`.

Solids of revolution (:func:`lathe`, :func:`vessel`) are revolved about z with a given number
of segments; two coaxial parts revolved with the same count share the same vertex angles, so a
shaft of circumradius ``r`` in a bore of circumradius ``r + radial_offset(c, n)`` has a lateral
gap of exactly ``c`` everywhere (the gap between two same-phase n-gons is the difference of
their apothems).

Precision trap: manifold3d keeps ``CrossSection`` coordinates at about single precision (a
coordinate of 0.05 m comes back ~3e-9 m off), while 3D primitives, extrusion heights and
translations stay in double precision. A face built one way and a face built the other way at
the same nominal coordinate are therefore a few nanometres apart: united, they leave sliver
triangles (which ingestion's repair then removes, opening the mesh). So solids that are united
overlap by a visible amount (>= 0.1 mm), and features meet curved profiles between, not at,
profile vertices. Two parts whose touching faces both come from cross-sections of the same
number (a lid's underside and its rim, both revolved) touch exactly.

A generator module describes its assembly with a :class:`Design`: the parts plus the
:class:`Fit` (insertions with clearance) and rest contacts that its tests check against the
meshes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from manifold3d import CrossSection, JoinType, Manifold

from assemlm.assets.procedural.base import Part

#: Segments of a medium revolved part (cups, bottles, lids).
SEGMENTS = 48
#: Segments of a small round feature (pins, knobs, handle tubes).
SMALL_SEGMENTS = 16
#: Margin (m) kept between a fit's checked band and the band's ends (floors, shoulders, lips).
BAND_MARGIN = 0.001
#: Far coordinate (m) for half-planes and cutters that must reach past any object.
FAR = 1.0

Point = tuple[float, float]


# ----------------------------------------------------------------------------- descriptions
@dataclass(frozen=True)
class Fit:
    """An insertion with lateral clearance along ``axis`` ("x", "y" or "z").

    For every coordinate ``lo <= s <= hi`` (m) along ``axis`` the cross-section of part
    ``inner`` perpendicular to the axis lies inside an opening of part ``outer``'s
    cross-section, and the smallest gap between ``inner`` and ``outer`` restricted to that
    band is ``clearance`` (m).
    """

    inner: str
    outer: str
    lo: float
    hi: float
    clearance: float
    axis: str = "z"


@dataclass(frozen=True)
class Design:
    """One generated object: ``parts`` (name, mesh) in metres, assembled; ``fits`` the
    insertions; ``rests`` pairs ``(upper, lower)`` of parts in touching contact (zero gap, no
    overlap), e.g. a lid on its rim."""

    parts: list[Part]
    fits: tuple[Fit, ...] = ()
    rests: tuple[tuple[str, str], ...] = ()


def band_fit(inner: str, outer: str, start: float, end: float, clearance: float, axis: str = "z") -> Fit:
    """The :class:`Fit` of an insertion spanning ``start..end`` (m) along ``axis``, shrunk by
    :data:`BAND_MARGIN` at both ends so floors, shoulders and lips stay outside the band."""
    if axis not in ("x", "y", "z"):
        raise ValueError(f"axis must be x, y or z, got {axis!r}")
    return Fit(inner, outer, float(start + BAND_MARGIN), float(end - BAND_MARGIN), float(clearance), axis)


# ----------------------------------------------------------------------------- clearances
def radial_offset(clearance: float, segments: int) -> float:
    """How much larger (m) a bore's circumradius must be than a coaxial, same-phase shaft's
    (both ``segments``-gons) for a lateral gap of ``clearance`` (m)."""
    return clearance / float(np.cos(np.pi / segments))


# ----------------------------------------------------------------------------- 2D sections
def polygon(points: Sequence[Point]) -> CrossSection:
    """A simple polygon as a cross-section, whatever the orientation of ``points``."""
    pts = np.asarray(points, dtype=np.float64)
    x, y = pts[:, 0], pts[:, 1]
    signed_area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    if signed_area < 0:
        pts = pts[::-1]
    return CrossSection([np.ascontiguousarray(pts)])


def rectangle(lo: Point, hi: Point) -> CrossSection:
    """Axis-aligned rectangle with corners ``lo`` and ``hi``."""
    (x0, y0), (x1, y1) = lo, hi
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"rectangle needs hi > lo, got {lo} .. {hi}")
    return polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])


def rounded_rect(
    width: float, depth: float, radius: float, centre: Point = (0.0, 0.0), segments: int = SMALL_SEGMENTS
) -> CrossSection:
    """``width`` x ``depth`` rectangle centred at ``centre`` with corners rounded by
    ``radius`` (m); ``segments`` per full circle of rounding."""
    if not 0 < radius < min(width, depth) / 2:
        raise ValueError(f"corner radius {radius} must be in (0, {min(width, depth) / 2})")
    core = CrossSection.square((width - 2 * radius, depth - 2 * radius), center=True)
    return core.offset(radius, JoinType.Round, circular_segments=segments).translate(centre)


def regular_polygon(
    circumradius: float, sides: int, phase_deg: float = 0.0, centre: Point = (0.0, 0.0)
) -> CrossSection:
    """Regular ``sides``-gon with a vertex at angle ``phase_deg`` from +x."""
    angles = np.deg2rad(phase_deg) + 2 * np.pi * np.arange(sides) / sides
    pts = np.stack([np.cos(angles), np.sin(angles)], axis=1) * circumradius + np.asarray(centre)
    return polygon(pts)


def axisym(half_profile: Sequence[Point]) -> CrossSection:
    """The ``(r, z)`` polygon ``half_profile`` (r >= 0, closed along the axis where it
    touches it) united with its mirror image about r = 0, so offsets treat the axis as
    interior."""
    pts = np.asarray(half_profile, dtype=np.float64)
    if (pts[:, 0] < 0).any():
        raise ValueError("half profile needs r >= 0")
    return polygon(pts) + polygon(pts * np.array([-1.0, 1.0]))


def thread_rings(r_inner: float, r_root: float, r_crest: float, pitch: float, z0: float, z1: float) -> CrossSection:
    """Half ``(r, z)`` section (r >= 0, for :func:`revolve`) of a screw thread approximated as
    stacked rings between heights ``z0..z1`` (m): root flat p/4, flank 5p/16, crest flat p/8,
    flank 5p/16, on a core from ``r_inner`` (0 for a solid rod) to ``r_root``."""
    if not (0 <= r_inner < r_root < r_crest and pitch > 0 and z1 - z0 >= pitch):
        raise ValueError("thread_rings needs 0 <= r_inner < r_root < r_crest, z1 - z0 >= pitch")
    outline: list[Point] = []
    rings = int((z1 - z0) // pitch)
    for i in range(rings):
        z = z0 + i * pitch
        outline += [(r_root, z), (r_root, z + pitch / 4), (r_crest, z + 9 * pitch / 16), (r_crest, z + 11 * pitch / 16)]
    outline += [(r_root, z0 + rings * pitch)]
    if z1 > z0 + rings * pitch + 1e-9:
        outline += [(r_root, z1)]
    return polygon([(r_inner, z0), *outline, (r_inner, outline[-1][1])])


# ----------------------------------------------------------------------------- 3D solids
def revolve(section: CrossSection, segments: int = SEGMENTS) -> Manifold:
    """Revolve an ``(r, z)`` section about z (only its r >= 0 side counts)."""
    return section.revolve(circular_segments=segments)


def lathe(half_profile: Sequence[Point], segments: int = SEGMENTS) -> Manifold:
    """Solid of revolution about z of the closed ``(r, z)`` polygon ``half_profile`` (m, r >= 0).

    The half polygon itself is revolved: revolving an :func:`axisym` section would leave
    duplicate vertices on the axis."""
    if min(r for r, _ in half_profile) < 0:
        raise ValueError("half profile needs r >= 0")
    return revolve(polygon(half_profile), segments)


def rod(radius: float, z0: float, z1: float, segments: int = SEGMENTS) -> Manifold:
    """Cylinder about z from height ``z0`` to ``z1`` (m), revolved like :func:`lathe` (same
    vertex angles as any lathe part with the same ``segments``)."""
    return lathe([(0.0, z0), (radius, z0), (radius, z1), (0.0, z1)], segments)


def prism(section: CrossSection, z0: float, z1: float) -> Manifold:
    """``section`` (in the xy-plane) extruded from height ``z0`` to ``z1`` (m)."""
    if z1 <= z0:
        raise ValueError(f"prism needs z1 > z0, got {z0}, {z1}")
    return section.extrude(z1 - z0).translate((0.0, 0.0, z0))


def rounded_box(
    width: float, depth: float, z0: float, z1: float, radius: float, centre: Point = (0.0, 0.0)
) -> Manifold:
    """Box ``width`` (x) by ``depth`` (y) from ``z0`` to ``z1`` (m) with vertical edges
    rounded by ``radius``."""
    return prism(rounded_rect(width, depth, radius, centre), z0, z1)


def hollow_box(width: float, depth: float, height: float, wall: float, radius: float) -> Manifold:
    """Closed rounded box ``width`` x ``depth`` x ``height`` (m) with ``wall``-thick sides,
    bottom and top, standing on z = 0, centred in x and y."""
    outer = rounded_rect(width, depth, radius)
    inner = rounded_rect(width - 2 * wall, depth - 2 * wall, max(radius - wall, 0.001))
    return prism(outer, 0.0, height) - prism(inner, wall, height - wall)


def extrude_x(section_yz: CrossSection, x0: float, x1: float) -> Manifold:
    """A section drawn in the (y, z) plane extruded along x from ``x0`` to ``x1`` (m)."""
    solid = section_yz.extrude(x1 - x0)  # (u, v, w) = (y, z, x - x0)
    return solid.transform(np.array([[0.0, 0.0, 1.0, x0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]))


def extrude_y(section_xz: CrossSection, y0: float, y1: float) -> Manifold:
    """A section drawn in the (x, z) plane extruded along y from ``y0`` to ``y1`` (m)."""
    solid = section_xz.extrude(y1 - y0)  # (u, v, w) = (x, z, y1 - y): a proper rotation
    return solid.transform(np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, y1], [0.0, 1.0, 0.0, 0.0]]))


def slab(z_lo: float, z_hi: float) -> Manifold:
    """A huge box between heights ``z_lo`` and ``z_hi`` (m), for trimming to a band."""
    return Manifold.cube((2 * FAR, 2 * FAR, z_hi - z_lo)).translate((-FAR, -FAR, z_lo))


def vessel(
    profile: Sequence[Point],
    wall: float,
    segments: int = SEGMENTS,
    *,
    cavity_from: float = 0.0,
    cavity_to: float | None = None,
    bore_radius: float | None = None,
    attachments: Sequence[Manifold] = (),
    cuts: Sequence[Manifold] = (),
) -> Manifold:
    """A hollow body of revolution with walls ``wall`` thick (m).

    ``profile`` is the outer ``(r, z)`` half-profile, from the axis at the bottom to the axis
    at the top. The cavity is the part of the solid above ``cavity_from`` shrunk by ``wall``:
    with ``cavity_to=None`` it is open at the top (a cup or pot: the outer wall is continued
    upwards before shrinking, so the rim is a flat ring at the profile's top); otherwise it is
    the part between ``cavity_from`` and ``cavity_to`` shrunk by ``wall`` and a vertical bore of
    ``bore_radius`` runs from the cavity out through the top (a neck). ``attachments``
    (handles, spouts) are united before the cavity is removed, so nothing pokes inside;
    ``cuts`` (a spout's bore) are removed last.
    """
    pts = [(float(r), float(z)) for r, z in profile]
    solid2d = axisym(pts)
    z_top = max(z for _, z in pts)
    if cavity_to is None:
        rim = max((p for p in pts if p[1] == z_top), key=lambda p: p[0])
        below = max((p for p in pts if p[1] < z_top), key=lambda p: p[1])
        slope = (rim[0] - below[0]) / (rim[1] - below[1])
        raise_by = 10 * wall
        extended = [p for p in pts if p[1] < z_top] + [
            rim,
            (rim[0] + slope * raise_by, z_top + raise_by),
            (0.0, z_top + raise_by),
        ]
        zone = axisym(extended) ^ rectangle((-FAR, cavity_from), (FAR, FAR))
        cavity2d = zone.offset(-wall, JoinType.Round, circular_segments=SMALL_SEGMENTS)
    else:
        if bore_radius is None:
            raise ValueError("a closed vessel needs bore_radius")
        zone = solid2d ^ rectangle((-FAR, cavity_from), (FAR, cavity_to))
        cavity2d = zone.offset(-wall, JoinType.Round, circular_segments=SMALL_SEGMENTS)
        cavity2d += rectangle((-bore_radius, cavity_to - 2 * wall), (bore_radius, z_top + FAR))
    body = lathe(pts, segments)
    for part in attachments:
        body += part
    body -= revolve(cavity2d, segments)
    for cut in cuts:
        body -= cut
    return body


def loop_handle(
    x_attach: float, z_low: float, z_high: float, tube_radius: float, inner_x: tuple[float, float], reach: float = 0.0
) -> Manifold:
    """A D-shaped handle in the xz-plane on the +x side (m): a half torus of major radius
    ``(z_high - z_low) / 2`` whose ends, at heights ``z_low`` and ``z_high``, are ``reach``
    beyond ``x_attach``, and straight tubes from those ends back to ``inner_x`` (x at the low
    and high end; put them inside the wall or cavity so the handle fuses with the body)."""
    major = (z_high - z_low) / 2
    if major <= tube_radius:
        raise ValueError("handle too short for its tube")
    arc = CrossSection.circle(tube_radius, SMALL_SEGMENTS).translate((major, 0.0))
    half_torus = arc.revolve(circular_segments=2 * SMALL_SEGMENTS, revolve_degrees=180.0)
    x_end = x_attach + reach
    handle = half_torus.rotate((0.0, 0.0, -90.0)).rotate((90.0, 0.0, 0.0))
    handle = handle.translate((x_end, 0.0, (z_low + z_high) / 2))
    for z, x_in in ((z_low, inner_x[0]), (z_high, inner_x[1])):
        length = x_end - x_in
        if length <= 0:
            raise ValueError("handle stub must point towards the body (inner_x < x_attach)")
        stub = Manifold.cylinder(length, tube_radius, tube_radius, circular_segments=SMALL_SEGMENTS)
        handle += stub.rotate((0.0, 90.0, 0.0)).translate((x_in, 0.0, z))
    return handle


def drop_in_lid(
    z_seat: float,
    flange_radius: float,
    thickness: float,
    lip_radius: float,
    lip_wall: float,
    lip_depth: float,
    dome_height: float,
    knob_radius: float,
    knob_height: float,
    segments: int = SEGMENTS,
) -> Manifold:
    """A lid resting on a rim at height ``z_seat`` (m): a flat flange out to
    ``flange_radius`` whose underside is at ``z_seat``, a domed shell ``thickness`` thick
    inside the lip, a lip ring (outer radius ``lip_radius``, ``lip_wall`` thick) hanging
    ``lip_depth`` below the seat into the opening, and a knob on top."""
    inner = lip_radius - lip_wall
    if not (knob_radius < inner < lip_radius < flange_radius):
        raise ValueError("lid needs knob_radius < lip inner radius < lip_radius < flange_radius")
    radii = np.linspace(0.0, inner, 9)
    rise = dome_height * (1 - (radii / inner) ** 2)
    underside = [(float(r), z_seat + float(h)) for r, h in zip(radii, rise)]
    top = [(float(r), z_seat + thickness + float(h)) for r, h in zip(radii[::-1], rise[::-1]) if r >= knob_radius]
    z_knob_base = z_seat + thickness + dome_height * (1 - (knob_radius / inner) ** 2)
    knob_top = z_seat + thickness + dome_height + knob_height
    half = [
        *underside,
        (inner, z_seat - lip_depth),
        (lip_radius, z_seat - lip_depth),
        (lip_radius, z_seat),
        (flange_radius, z_seat),
        (flange_radius, z_seat + thickness),
        *top,
        (knob_radius, z_knob_base),
        (knob_radius * 1.25, knob_top - knob_radius * 0.5),
        (knob_radius * 0.8, knob_top),
        (0.0, knob_top),
    ]
    return lathe(half, segments)
