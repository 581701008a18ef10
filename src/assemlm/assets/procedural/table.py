"""``table`` (furniture): tables beyond ``four_leg_table``, in three styles.

- ``four legs`` (60 %): a rectangular top 0.8-1.8 m wide, 0.6-1.0 m deep (at most its
  width), 0.40-0.78 m high (coffee to dining), 0.02-0.05 m thick, on four legs 0.04-0.08 m
  across inset 0-0.08 m. Square legs may carry aprons (``rail_front`` / ``_back`` /
  ``_left`` / ``_right``, 0.06-0.12 m tall, 0.018-0.025 m thick, right under the top) and a
  lower ``shelf`` (0.015-0.025 m thick, 0.08-0.25 m above the floor) between the front and
  back legs, flush with their outer faces; legs without either may be round.
- ``three legs`` (20 %): a round top 0.5-1.0 m across on three round legs (0.035-0.06 m)
  at 120 degrees.
- ``pedestal`` (20 %): a round or square top 0.6-1.0 m across on one column, either a
  cylinder (radius 0.04-0.08 m) on a round ``base`` plate (radius 0.2-0.35 m) or a square
  post (0.06-0.12 m) on a square ``hub`` with four ``foot_*`` bars reaching 0.22-0.38 m out;
  optionally a ``top_support`` plate (0.015-0.03 m) under the top.

Parts: ``tabletop`` first, then legs or column parts: 3 to 10 parts. Lengths in metres,
z up, front is -y; parts touch face to face.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._furniture import (
    ROUND_SEGMENTS,
    LegGrid,
    box_part,
    z_cylinder_part,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator

#: Segments of round tabletops (bigger than legs, so more segments).
TOP_SEGMENTS = 96
#: (name, unit direction in xy) of the four feet of a square pedestal.
FEET = (("foot_front", (0, -1)), ("foot_back", (0, 1)), ("foot_left", (-1, 0)), ("foot_right", (1, 0)))


def _round_top(radius: float, z_lo: float, z_hi: float) -> Part:
    return z_cylinder_part("tabletop", (0.0, 0.0), radius, z_lo, z_hi, TOP_SEGMENTS)


def _four_legs(rng: np.random.Generator, height: float, top_t: float) -> list[Part]:
    width = rng.uniform(0.8, 1.8)
    depth = rng.uniform(0.6, min(1.0, width))
    leg = rng.uniform(0.04, 0.08)
    inset = rng.uniform(0.0, 0.08)
    leg_top = height - top_t
    grid = LegGrid.under(width / 2 - inset, depth / 2 - inset, leg, leg_top)
    with_rails = rng.random() < 0.6
    with_shelf = rng.random() < 0.4
    round_legs = not (with_rails or with_shelf) and rng.random() < 0.5

    parts = [box_part("tabletop", (-width / 2, -depth / 2, leg_top), (width / 2, depth / 2, height))]
    parts += grid.legs(round_legs)
    if with_rails:
        apron = rng.uniform(0.06, 0.12)
        thickness = rng.uniform(0.018, 0.025)
        rail_inset = rng.uniform(0.0, leg - thickness)
        parts += grid.long_rails("rail", leg_top - apron, leg_top, thickness, rail_inset)
        parts += grid.cross_rails("rail", leg_top - apron, leg_top, thickness, rail_inset)
    if with_shelf:
        shelf_t = rng.uniform(0.015, 0.025)
        z = rng.uniform(0.08, min(0.25, 0.4 * leg_top))
        x_out = grid.xs[-1] + leg / 2
        y_lo, y_hi = grid.ys[0] + leg / 2, grid.ys[1] - leg / 2
        parts.append(box_part("shelf", (-x_out, y_lo, z), (x_out, y_hi, z + shelf_t)))
    return parts


def _three_legs(rng: np.random.Generator, height: float, top_t: float) -> list[Part]:
    radius = rng.uniform(0.25, 0.5)
    leg_r = rng.uniform(0.0175, 0.03)
    reach = radius - rng.uniform(0.03, 0.12) - leg_r
    phase = rng.uniform(0, 2 * np.pi)
    leg_top = height - top_t
    parts = [_round_top(radius, leg_top, height)]
    for i in range(3):
        angle = phase + 2 * np.pi * i / 3
        centre = (reach * np.cos(angle), reach * np.sin(angle))
        parts.append(z_cylinder_part(f"leg_{i + 1}", centre, leg_r, 0.0, leg_top, ROUND_SEGMENTS))
    return parts


def _pedestal(rng: np.random.Generator, height: float, top_t: float) -> list[Part]:
    size = rng.uniform(0.6, 1.0)
    leg_top = height - top_t
    if rng.random() < 0.5:
        parts = [_round_top(size / 2, leg_top, height)]
    else:
        parts = [box_part("tabletop", (-size / 2, -size / 2, leg_top), (size / 2, size / 2, height))]
    column_top = leg_top
    support: list[Part] = []
    if rng.random() < 0.5:
        plate = rng.uniform(0.015, 0.03)
        half = rng.uniform(0.12, 0.3 * size)
        column_top = leg_top - plate
        support = [box_part("top_support", (-half, -half, column_top), (half, half, leg_top))]
    if rng.random() < 0.5:
        base_t = rng.uniform(0.02, 0.04)
        column_r = rng.uniform(0.04, 0.08)
        parts += [
            z_cylinder_part("column", (0, 0), column_r, base_t, column_top, ROUND_SEGMENTS),
            z_cylinder_part("base", (0, 0), rng.uniform(0.2, 0.35), 0.0, base_t, TOP_SEGMENTS),
        ]
    else:
        parts += _square_pedestal(rng, column_top)
    return parts + support


def _square_pedestal(rng: np.random.Generator, column_top: float) -> list[Part]:
    """A square post on a square hub, four feet ending at the hub's faces."""
    post = rng.uniform(0.06, 0.12)
    hub = post + rng.uniform(0.0, 0.04)
    hub_h = rng.uniform(0.04, 0.08)
    foot_h = rng.uniform(0.025, hub_h)
    foot_w = rng.uniform(0.04, hub)
    reach = rng.uniform(0.22, 0.38)
    parts = [
        box_part("column", (-post / 2, -post / 2, hub_h), (post / 2, post / 2, column_top)),
        box_part("hub", (-hub / 2, -hub / 2, 0.0), (hub / 2, hub / 2, hub_h)),
    ]
    for name, (dx, dy) in FEET:
        along = sorted((hub / 2 * (dx + dy), reach * (dx + dy)))
        across = (-foot_w / 2, foot_w / 2)
        (x_lo, x_hi), (y_lo, y_hi) = (along, across) if dx else (across, along)
        parts.append(box_part(name, (x_lo, y_lo, 0.0), (x_hi, y_hi, foot_h)))
    return parts


STYLES = ((_four_legs, 0.6), (_three_legs, 0.2), (_pedestal, 0.2))


def build(rng: np.random.Generator) -> list[Part]:
    """A table in metres (see the module docstring for styles, dimensions and part names)."""
    height = rng.uniform(0.40, 0.78)
    top_t = rng.uniform(0.02, 0.05)
    style = STYLES[int(rng.choice(len(STYLES), p=[w for _, w in STYLES]))][0]
    return style(rng, height, top_t)


GENERATOR = ProceduralGenerator(name="table", macro_category="furniture", build=build)
