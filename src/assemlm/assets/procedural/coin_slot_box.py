"""``coin_slot_box`` (daily): a coin half inserted into the slot of a closed money box.

The box is a hollow rounded box (closed on all sides) with a slot through its top; the coin
(a disc with a raised rim, standing on edge in the slot's plane) has its centre within 0.1
diameter of the top face, so about half of it is inside. The slot clears the coin's faces by
the clearance and its ends by at least as much; the coin touches nothing.

Dimensions (metres, drawn uniformly): box 0.08-0.14 x 0.06-0.10 x 0.06-0.11, walls
0.003-0.006, corner radius 0.004-0.010; coin radius 0.009-0.014, thickness 0.0015-0.0024, rim
0.0008-0.0012 wide and 0.0001-0.0002 proud; insertion 0.4-0.6 of the diameter; clearance
0.0003-0.0008 (faces), clearance to 0.002 (slot ends).
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    hollow_box,
    lathe,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh


def coin(radius: float, thickness: float, rim_width: float, relief: float) -> Manifold:
    """A coin with axis y centred at the origin: a disc ``thickness`` thick at its rim, whose
    faces inside the rim are recessed by ``relief`` (m)."""
    t, b = thickness / 2, radius - rim_width
    solid = lathe(
        [
            (0.0, -t + relief),
            (b, -t + relief),
            (b, -t),
            (radius, -t),
            (radius, t),
            (b, t),
            (b, t - relief),
            (0.0, t - relief),
        ]
    )
    return solid.rotate((90.0, 0.0, 0.0))


def design(rng: np.random.Generator) -> Design:
    """Parts ``box`` and ``coin`` (see the module docstring for the ranges)."""
    width, depth = rng.uniform(0.08, 0.14), rng.uniform(0.06, 0.10)
    height, wall = rng.uniform(0.06, 0.11), rng.uniform(0.003, 0.006)
    corner = rng.uniform(0.004, 0.010)
    radius, thickness = rng.uniform(0.009, 0.014), rng.uniform(0.0015, 0.0024)
    rim_width, relief = rng.uniform(0.0008, 0.0012), rng.uniform(0.0001, 0.0002)
    inserted = rng.uniform(0.4, 0.6)
    clearance = rng.uniform(0.0003, 0.0008)
    end_clearance = rng.uniform(clearance, 0.002)

    slack_x = width / 2 - wall - radius - end_clearance - 0.003
    slack_y = depth / 2 - wall - thickness - 0.003
    cx, cy = rng.uniform(-slack_x, slack_x), rng.uniform(-slack_y, slack_y)
    half_len, half_w = radius + end_clearance, thickness / 2 + clearance
    container = hollow_box(width, depth, height, wall, corner)
    container -= box((cx - half_len, cy - half_w, height - wall - 0.01), (cx + half_len, cy + half_w, height + 0.01))
    cz = height + (0.5 - inserted) * 2 * radius
    piece = coin(radius, thickness, rim_width, relief).translate((cx, cy, cz))

    return Design(
        parts=[("box", to_trimesh(container)), ("coin", to_trimesh(piece))],
        fits=(band_fit("coin", "box", height - wall, height, clearance),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``box`` and ``coin`` in metres, assembled (coin half inserted)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="coin_slot_box", macro_category="daily", build=build)
