"""``peg_in_hole`` (daily): a block with a blind hole and a cylindrical peg standing in it.

The peg rests on the bottom of the hole (axial contact) with a small radial clearance
(0.1 to 0.4 mm) and sticks out of the block's top. Lengths in metres, z up.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh, z_cylinder

#: Minimum wall (m) between the hole and the block's sides.
WALL = 0.004


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``block`` and ``peg`` in metres; block footprint 4-8 cm, hole radius 0.6-1.5 cm."""
    width, depth = rng.uniform(0.04, 0.08, size=2)
    height = rng.uniform(0.025, 0.06)
    hole_r = rng.uniform(0.006, min(0.015, min(width, depth) / 2 - WALL - 0.002))
    clearance = rng.uniform(0.0001, 0.0004)
    hole_depth = rng.uniform(0.4, 0.8) * height
    protrusion = rng.uniform(0.01, 0.04)
    slack_x, slack_y = width / 2 - WALL - hole_r, depth / 2 - WALL - hole_r
    centre_x, centre_y = rng.uniform(-slack_x, slack_x), rng.uniform(-slack_y, slack_y)

    bottom = (centre_x, centre_y, height - hole_depth)
    cutter = z_cylinder(hole_r, hole_depth + 0.01, bottom)  # pokes out of the top face
    block = box((-width / 2, -depth / 2, 0.0), (width / 2, depth / 2, height)) - cutter
    peg = z_cylinder(hole_r - clearance, hole_depth + protrusion, bottom)
    return [("block", to_trimesh(block)), ("peg", to_trimesh(peg))]


GENERATOR = ProceduralGenerator(name="peg_in_hole", macro_category="daily", build=build)
