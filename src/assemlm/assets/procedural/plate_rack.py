"""``plate_rack`` (daily): one or two plates standing on edge in the slots of a slotted rack.

The rack is a rounded block with a row of closed, flat-bottomed slots across it (slots run
along x, plates stand in xz-planes). A plate is a solid of revolution: a flat well, a conical
wall and a flat rim. Standing on edge, its rim rests on a slot's floor; the slot clears the
rim's faces by the clearance and the rim's ends (along x) by 0.001-0.003. Only the flat rim
enters the slot (the rim is wider than the slot is deep).

Dimensions (metres, drawn uniformly): plate radius 0.100-0.140, rim 0.004-0.006 thick and
0.020-0.035 wide, well radius 0.45-0.65 of the rim's inner radius, depth 0.012-0.022; rack
3-6 slots 0.030-0.045 apart, 0.008-0.015 deep, block 0.020-0.035 high, 0.010-0.020 of
material around the slots; 1-2 plates (in distinct slots); clearance 0.0003-0.0008.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    lathe,
    rounded_box,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh

#: Segments of the plate's outline.
PLATE_SEGMENTS = 64


def plate(radius: float, rim_t: float, rim_w: float, well_r: float, depth: float) -> Manifold:
    """A plate with axis z and its well's underside at z = 0: the rim (z from ``depth`` to
    ``depth + rim_t``) spans radii ``radius - rim_w`` .. ``radius`` (m)."""
    rim_in = radius - rim_w
    return lathe(
        [
            (0.0, 0.0),
            (well_r, 0.0),
            (rim_in, depth),
            (radius, depth),
            (radius, depth + rim_t),
            (rim_in - 0.5 * rim_t, depth + rim_t),
            (well_r - 0.5 * rim_t, rim_t),
            (0.0, rim_t),
        ],
        PLATE_SEGMENTS,
    )


def standing(solid: Manifold, rim_mid: float, slot_y: float, floor_z: float) -> Manifold:
    """``solid`` (a plate with axis z) stood on edge: axis along y with the rim's mid-plane
    (z = ``rim_mid`` before) at ``y = slot_y``, its lowest point at ``floor_z`` (m)."""
    upright = solid.rotate((90.0, 0.0, 0.0))  # z -> -y, y -> z
    upright = upright.translate((0.0, slot_y + rim_mid, 0.0))
    return upright.translate((0.0, 0.0, floor_z - upright.bounding_box()[2]))


def design(rng: np.random.Generator) -> Design:
    """Parts ``rack`` and ``plate_0`` (and ``plate_1``) (see the module docstring)."""
    radius, rim_t, rim_w = (rng.uniform(0.100, 0.140), rng.uniform(0.004, 0.006), rng.uniform(0.020, 0.035))
    well_r, depth = rng.uniform(0.45, 0.65) * (radius - rim_w), rng.uniform(0.012, 0.022)
    slots, pitch = int(rng.integers(3, 7)), rng.uniform(0.030, 0.045)
    slot_d, height = rng.uniform(0.008, 0.015), rng.uniform(0.020, 0.035)
    margin, end_gap = rng.uniform(0.010, 0.020), rng.uniform(0.001, 0.003)
    plates = int(rng.integers(1, 3))
    chosen = np.sort(rng.choice(slots, size=plates, replace=False))
    clearance = rng.uniform(0.0003, 0.0008)

    slot_ys = (np.arange(slots) - (slots - 1) / 2) * pitch
    floor_z = height - slot_d
    shape = plate(radius, rim_t, rim_w, well_r, depth)
    placed = [standing(shape, depth + rim_t / 2, float(slot_ys[i]), floor_z) for i in chosen]
    in_slot = placed[0] ^ box((-1.0, -1.0, floor_z - 0.001), (1.0, 1.0, height))
    lo_x, _, _, hi_x, _, _ = in_slot.bounding_box()
    half_len = max(-lo_x, hi_x) + end_gap
    half_w = rim_t / 2 + clearance

    length_y = (slots - 1) * pitch + 2 * (half_w + margin)
    rack = rounded_box(2 * (half_len + margin), length_y, 0.0, height, 0.005)
    for y in slot_ys:
        rack -= box((-half_len, y - half_w, floor_z), (half_len, y + half_w, height + 0.01))

    parts = [("rack", to_trimesh(rack))]
    parts += [(f"plate_{k}", to_trimesh(p)) for k, p in enumerate(placed)]
    names = [n for n, _ in parts[1:]]
    return Design(
        parts=parts,
        fits=tuple(band_fit(n, "rack", floor_z, height, clearance) for n in names),
        rests=tuple((n, "rack") for n in names),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``rack`` and ``plate_0`` (and ``plate_1``) in metres, assembled."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="plate_rack", macro_category="daily", build=build)
