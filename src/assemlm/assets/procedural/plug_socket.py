"""``plug_socket`` (daily): a two-blade mains plug pushed into a socket lying face up.

The socket is a rounded faceplate block with two blind blade slots and a screw hole; the plug
is a rounded body with a cord stub and two flat blades (each with the usual hole near its tip).
The plug body rests on the socket face; each blade sits in its slot with lateral clearance and
its tip clears the slot floor.

Dimensions (metres, drawn uniformly): socket 0.070-0.086 x 0.070-0.086, 0.020-0.032 high
(at least 0.003 under a slot); blades 0.0060-0.0080 wide, 0.0015-0.0020 thick, 0.014-0.018
long, 0.0115-0.0140 apart (centre to centre); slot floor 0.002-0.004 below a blade tip;
plug body 0.024-0.032 x 0.015-0.020, 0.018-0.030 high; cord 0.003-0.004 radius, 0.02-0.04
long; clearance 0.0003-0.0008.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural._daily import (
    SMALL_SEGMENTS,
    Design,
    band_fit,
    rod,
    rounded_box,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh


def _blades(spacing: float, width: float, thickness: float, z0: float, z1: float, grow: float = 0.0) -> Manifold:
    """The two blades (or, with ``grow`` > 0, their slots) between heights z0..z1: thin along
    x, wide along y, centred at x = +-spacing/2."""
    half_t, half_w = thickness / 2 + grow, width / 2 + grow
    return sum(
        (box((x - half_t, -half_w, z0), (x + half_t, half_w, z1)) for x in (-spacing / 2, spacing / 2)), Manifold()
    )


def design(rng: np.random.Generator) -> Design:
    """Parts ``socket`` and ``plug`` (see the module docstring for the ranges)."""
    width, depth = rng.uniform(0.070, 0.086, size=2)
    blade_w, blade_t = rng.uniform(0.006, 0.008), rng.uniform(0.0015, 0.002)
    blade_len, spacing = rng.uniform(0.014, 0.018), rng.uniform(0.0115, 0.014)
    floor_gap = rng.uniform(0.002, 0.004)
    height = rng.uniform(max(0.020, blade_len + floor_gap + 0.003), 0.032)
    body_w, body_d = rng.uniform(0.024, 0.032), rng.uniform(0.015, 0.020)
    body_h = rng.uniform(0.018, 0.030)
    cord_r, cord_len = rng.uniform(0.003, 0.004), rng.uniform(0.02, 0.04)
    clearance = rng.uniform(0.0003, 0.0008)

    face = height
    tip = face - blade_len
    socket = rounded_box(width, depth, 0.0, height, 0.006)
    socket -= _blades(spacing, blade_w, blade_t, tip - floor_gap, face + 0.01, grow=clearance)
    screw_y = -(depth / 2 - 0.008)
    socket -= rod(0.0015, face - 0.004, face + 0.01, SMALL_SEGMENTS).translate((0, screw_y, 0))

    plug = rounded_box(body_w, body_d, face, face + body_h, 0.004)
    plug += rod(cord_r, face + body_h - 0.001, face + body_h + cord_len, SMALL_SEGMENTS)
    blades = _blades(spacing, blade_w, blade_t, tip, face + 0.001)
    tip_hole = rod(0.0015, -0.01, 0.01, SMALL_SEGMENTS).rotate((0.0, 90.0, 0.0))
    plug += blades - tip_hole.translate((0.0, 0.0, tip + 0.004))

    return Design(
        parts=[("socket", to_trimesh(socket)), ("plug", to_trimesh(plug))],
        fits=(band_fit("plug", "socket", tip, face, clearance),),
        rests=(("plug", "socket"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``socket`` and ``plug`` in metres, assembled (plug fully pushed in)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="plug_socket", macro_category="daily", build=build)
