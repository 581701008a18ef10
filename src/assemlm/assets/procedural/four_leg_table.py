"""``four_leg_table`` (furniture): a tabletop slab on four square legs under its corners.

Front is -y, left is -x. Legs end exactly at the underside of the top (face contact).
Lengths in metres, z up.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh

#: (name, sign of x, sign of y) for each leg.
LEGS = (
    ("leg_front_left", -1.0, -1.0),
    ("leg_front_right", 1.0, -1.0),
    ("leg_back_left", -1.0, 1.0),
    ("leg_back_right", 1.0, 1.0),
)


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``tabletop`` then the four legs, in metres (width 0.6-1.6 m, height 0.45-0.8 m)."""
    width = rng.uniform(0.6, 1.6)
    depth = rng.uniform(0.4, min(1.0, width))
    height = rng.uniform(0.45, 0.8)
    top_thickness = rng.uniform(0.02, 0.05)
    leg = rng.uniform(0.03, 0.08)
    inset = rng.uniform(0.0, min(0.1, depth / 4))
    leg_top = height - top_thickness

    parts: list[Part] = [
        ("tabletop", to_trimesh(box((-width / 2, -depth / 2, leg_top), (width / 2, depth / 2, height))))
    ]
    for name, sx, sy in LEGS:
        cx = sx * (width / 2 - inset - leg / 2)
        cy = sy * (depth / 2 - inset - leg / 2)
        solid = box((cx - leg / 2, cy - leg / 2, 0.0), (cx + leg / 2, cy + leg / 2, leg_top))
        parts.append((name, to_trimesh(solid)))
    return parts


GENERATOR = ProceduralGenerator(name="four_leg_table", macro_category="furniture", build=build)
