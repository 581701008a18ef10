"""``toaster_bread`` (daily): a slice of bread standing in one of the two slots of a toaster.

The toaster is a rounded block with two long blind slots on top and a lever on its +x side.
The bread slice (a flat slab: a rectangle topped by a two-lobed crown, corners rounded) stands
on the slot's floor and sticks out of the top; the slot clears its faces by the clearance and
its ends by at least as much.

Dimensions (metres, drawn uniformly): toaster 0.26-0.32 x 0.15-0.20 x 0.17-0.21, corner radius
0.020-0.040, slots 0.050-0.070 apart (centre to centre); bread 0.090-0.120 wide, 0.080-0.110
tall below the crown (crown 0.27 x width tall), 0.012-0.020 thick; slot depth 0.60-0.80 of the
bread's straight height; clearance 0.0004-0.0010 (faces), clearance to 0.003 (ends).
"""

from __future__ import annotations

import numpy as np
from manifold3d import CrossSection, JoinType

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    extrude_y,
    rectangle,
    rounded_box,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh

#: Radius (m) of the bread's rounded corners.
CRUST_ROUNDING = 0.005


def bread_outline(width: float, height: float) -> CrossSection:
    """The slice's outline in the (x, z) plane, bottom edge on z = 0 centred at x = 0: a
    ``width`` x ``height`` rectangle under a crown of two lobes of radius 0.27 x ``width``
    (no wider than the rectangle), every corner rounded by :data:`CRUST_ROUNDING` (m)."""
    lobe = 0.27 * width
    outline = rectangle((-width / 2, 0.0), (width / 2, height))
    for x in (-0.23 * width, 0.23 * width):
        outline += CrossSection.circle(lobe, 32).translate((x, height))
    r = CRUST_ROUNDING
    return outline.offset(-r, JoinType.Round, circular_segments=16).offset(r, JoinType.Round, circular_segments=16)


def design(rng: np.random.Generator) -> Design:
    """Parts ``toaster`` and ``bread`` (see the module docstring for the ranges)."""
    width, depth, height = rng.uniform([0.26, 0.15, 0.17], [0.32, 0.20, 0.21])
    corner, spacing = rng.uniform(0.020, 0.040), rng.uniform(0.050, 0.070)
    bread_w, bread_h, bread_t = rng.uniform([0.090, 0.080, 0.012], [0.120, 0.110, 0.020])
    slot_frac = rng.uniform(0.60, 0.80)
    clearance = rng.uniform(0.0004, 0.0010)
    end_gap = rng.uniform(clearance, 0.003)
    slot_y = float(rng.choice([-1.0, 1.0])) * spacing / 2

    floor_z = height - slot_frac * bread_h
    half_len, half_w = bread_w / 2 + end_gap, bread_t / 2 + clearance
    toaster = rounded_box(width, depth, 0.0, height, corner)
    for y in (-spacing / 2, spacing / 2):
        toaster -= box((-half_len, y - half_w, floor_z), (half_len, y + half_w, height + 0.01))
    lever_z = height * 0.45
    toaster += box((width / 2 - 0.002, -0.008, lever_z), (width / 2 + 0.015, 0.008, lever_z + 0.01))

    outline = bread_outline(bread_w, bread_h).translate((0.0, floor_z))
    bread = extrude_y(outline, slot_y - bread_t / 2, slot_y + bread_t / 2)

    return Design(
        parts=[("toaster", to_trimesh(toaster)), ("bread", to_trimesh(bread))],
        fits=(band_fit("bread", "toaster", floor_z, height, clearance),),
        rests=(("bread", "toaster"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``toaster`` and ``bread`` in metres, assembled (bread down in its slot)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="toaster_bread", macro_category="daily", build=build)
