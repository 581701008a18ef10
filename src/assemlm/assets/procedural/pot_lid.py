"""``pot_lid`` (daily): a domed lid resting on the rim of a cooking pot with two side handles.

The pot is a hollow straight-walled body of revolution with a rounded base edge and two
D-shaped handles at opposite sides under the rim. The lid's flat flange rests on the rim (and
overhangs it); its lip hangs inside the pot wall with the clearance; a knob sits on the dome.

Dimensions (metres, drawn uniformly): pot inner radius 0.080-0.130, height 0.080-0.150, wall
0.002-0.004, base edge radius 0.010-0.020; handles 0.025-0.040 tall, top 0.012-0.020 under
the rim, 0.005-0.015 out from the wall, tube radius 0.004-0.006; lid flange 0.002-0.006 past
the wall, 0.002-0.003 thick, dome 0.010-0.030 high, lip 0.0015-0.0025 thick and 0.006-0.012
deep, knob radius 0.008-0.015, 0.012-0.025 high; clearance 0.0003-0.0008.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    drop_in_lid,
    loop_handle,
    radial_offset,
    vessel,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh

#: Segments of the pot and its lid.
SEGMENTS = 64


def pot_profile(radius: float, height: float, edge_r: float) -> list[tuple[float, float]]:
    """Outer (r, z) half-profile of a straight pot of outer ``radius`` with a rounded base
    edge of radius ``edge_r`` (m)."""
    angles = np.linspace(-np.pi / 2, 0.0, 7)
    edge = [(radius - edge_r + edge_r * np.cos(a), edge_r + edge_r * np.sin(a)) for a in angles]
    return [(0.0, 0.0), *edge, (radius, height), (0.0, height)]


def design(rng: np.random.Generator) -> Design:
    """Parts ``pot`` and ``lid`` (see the module docstring for the ranges)."""
    inner_r, height = rng.uniform(0.080, 0.130), rng.uniform(0.080, 0.150)
    wall, edge_r = rng.uniform(0.002, 0.004), rng.uniform(0.010, 0.020)
    handle_h, handle_drop = rng.uniform(0.025, 0.040), rng.uniform(0.012, 0.020)
    reach, tube_r = rng.uniform(0.005, 0.015), rng.uniform(0.004, 0.006)
    overhang, lid_t = rng.uniform(0.002, 0.006), rng.uniform(0.002, 0.003)
    dome_h, lip_wall, lip_depth = (rng.uniform(0.010, 0.030), rng.uniform(0.0015, 0.0025), rng.uniform(0.006, 0.012))
    knob_r, knob_h = rng.uniform(0.008, 0.015), rng.uniform(0.012, 0.025)
    clearance = rng.uniform(0.0003, 0.0008)

    radius = inner_r + wall
    z_high = height - handle_drop
    handle = loop_handle(radius, z_high - handle_h, z_high, tube_r, (inner_r - 0.001, inner_r - 0.001), reach)
    pot = vessel(
        pot_profile(radius, height, edge_r), wall, SEGMENTS, attachments=(handle, handle.rotate((0.0, 0.0, 180.0)))
    )

    lid = drop_in_lid(
        height,
        radius + overhang,
        lid_t,
        inner_r - radial_offset(clearance, SEGMENTS),
        lip_wall,
        lip_depth,
        dome_h,
        knob_r,
        knob_h,
        SEGMENTS,
    )

    return Design(
        parts=[("pot", to_trimesh(pot)), ("lid", to_trimesh(lid))],
        fits=(band_fit("lid", "pot", height - lip_depth, height, clearance),),
        rests=(("lid", "pot"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``pot`` and ``lid`` in metres, assembled (lid on the rim)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="pot_lid", macro_category="daily", build=build)
