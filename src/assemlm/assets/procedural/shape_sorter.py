"""``shape_sorter`` (daily): a toy block pushed part-way into its matching hole of a sorter box.

The sorter is a closed hollow rounded box with four shaped holes (four distinct shapes out of
:data:`SHAPES`) in a 2 x 2 grid on its top. The block is a prism whose section is its hole
shrunk by the clearance (so the gap is the clearance all round); it passes through the top
wall and touches nothing.

Dimensions (metres, drawn uniformly): box 0.12-0.18 wide, 0.85-1.0 of that deep, 0.10-0.16
high, walls 0.004-0.008, corner radius 0.006-0.012; hole circumradius 0.012 to min(0.022, a
quarter of the box's smaller side minus the wall minus 0.003), each turned 0-360 degrees;
block 0.030-0.050 tall, inserted 0.35-0.60 of its height (at least the wall + 0.002); clearance
0.0003-0.0010.
"""

from __future__ import annotations

import numpy as np
from manifold3d import CrossSection, JoinType

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    hollow_box,
    polygon,
    prism,
    rectangle,
    regular_polygon,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh

SHAPES = ("circle", "square", "triangle", "pentagon", "hexagon", "star", "cross")
#: Sides of each regular-polygon shape.
SIDES = {"circle": 32, "square": 4, "triangle": 3, "pentagon": 5, "hexagon": 6}


def star(circumradius: float, points: int = 5, inner_ratio: float = 0.5) -> CrossSection:
    """A ``points``-pointed star with a tip at +x."""
    angles = np.pi * np.arange(2 * points) / points
    radii = np.where(np.arange(2 * points) % 2 == 0, 1.0, inner_ratio) * circumradius
    return polygon(np.stack([np.cos(angles), np.sin(angles)], axis=1) * radii[:, None])


def cross(circumradius: float) -> CrossSection:
    """A plus sign whose arm tips' corners lie on the circle of ``circumradius``."""
    half_w = 0.35 * circumradius
    half_l = float(np.sqrt(circumradius**2 - half_w**2))
    arm = rectangle((-half_l, -half_w), (half_l, half_w))
    return arm + arm.rotate(90.0)


def shape_section(kind: str, circumradius: float, turn_deg: float, centre: tuple[float, float]) -> CrossSection:
    """The hole (or block) outline of ``kind`` fitting in a circle of ``circumradius`` (m),
    turned by ``turn_deg`` and centred at ``centre``."""
    if kind in SIDES:
        section = regular_polygon(circumradius, SIDES[kind])
    elif kind == "star":
        section = star(circumradius)
    elif kind == "cross":
        section = cross(circumradius)
    else:
        raise ValueError(f"unknown shape {kind!r}")
    return section.rotate(turn_deg).translate(centre)


def design(rng: np.random.Generator) -> Design:
    """Parts ``sorter`` and ``block`` (see the module docstring for the ranges)."""
    width = rng.uniform(0.12, 0.18)
    depth, height = rng.uniform(0.85, 1.0) * width, rng.uniform(0.10, 0.16)
    wall, corner = rng.uniform(0.004, 0.008), rng.uniform(0.006, 0.012)
    kinds = [SHAPES[i] for i in rng.choice(len(SHAPES), size=4, replace=False)]
    hole_r = rng.uniform(0.012, min(0.022, min(width, depth) / 4 - wall - 0.003), size=4)
    turns = rng.uniform(0.0, 360.0, size=4)
    which = int(rng.integers(4))
    block_h, inserted = rng.uniform(0.030, 0.050), rng.uniform(0.35, 0.60)
    clearance = rng.uniform(0.0003, 0.0010)

    centres = [(sx * width / 4, sy * depth / 4) for sx in (-1, 1) for sy in (-1, 1)]
    holes = [shape_section(k, r, t, c) for k, r, t, c in zip(kinds, hole_r, turns, centres)]
    sorter = hollow_box(width, depth, height, wall, corner)
    for hole in holes:
        sorter -= prism(hole, height - wall - 0.01, height + 0.01)

    bottom = height - max(inserted * block_h, wall + 0.002)
    block = prism(holes[which].offset(-clearance, JoinType.Miter), bottom, bottom + block_h)

    return Design(
        parts=[("sorter", to_trimesh(sorter)), ("block", to_trimesh(block))],
        fits=(band_fit("block", "sorter", height - wall, height, clearance),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``sorter`` and ``block`` in metres, assembled (block part-way into its hole)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="shape_sorter", macro_category="daily", build=build)
