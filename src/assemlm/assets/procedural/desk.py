"""``desk`` (furniture): a top on two side panels or four legs, optional modesty panel and
drawer unit.

Dimensions (metres): top 1.0-1.8 wide, 0.55-0.8 deep, 0.72-0.76 high, 0.02-0.04 thick.

- ``panels`` (50 %): ``panel_left`` / ``panel_right`` 0.018-0.03 thick, set in 0-0.05 from
  the top's ends, 0-0.05 from its front and 0-0.03 from its back.
- ``legs`` (50 %): legs 0.04-0.06 across, inset 0-0.05 (round when nothing attaches to
  them); optional side aprons ``rail_left`` / ``rail_right`` 0.06-0.10 tall under the top.

Optional ``modesty_panel`` (60 %) at the back, 0.25-0.5 tall, 0.012-0.02 thick, hanging
from the top between the supports. Optional drawer unit (50 %) on one side against the
inner face of the panel or legs: a ``drawer_unit`` carcass open at the front (0.35-0.45
wide, walls 0.015-0.02), either standing on the floor with 2-3 drawers or hanging under the
top (0.14-0.20 tall) with one; ``drawer_*`` are open trays touching the carcass walls,
optionally with ``handle_*`` knobs. Front is -y; parts touch face to face. Parts: 3 to 15.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._furniture import (
    LegGrid,
    box_part,
    knob,
    open_front_box,
    open_front_cavity,
    solid_part,
    stack,
    tray,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator


def _drawer_unit(
    rng: np.random.Generator,
    side: float,
    x_face: float,
    y_lo: float,
    y_hi: float,
    under_top: float,
) -> tuple[list[Part], float]:
    """A carcass with drawers whose outer side lies on ``x = x_face`` (the support's inner
    face) on ``side`` (+1 right, -1 left), spanning ``y_lo`` .. ``y_hi``, its top under the
    desk top. Returns its parts and the x of its other side face."""
    width = rng.uniform(0.35, 0.45)
    wall = rng.uniform(0.015, 0.02)
    x_other = x_face - side * width
    x_lo, x_hi = sorted((x_face, x_other))
    if rng.random() < 0.6:
        z_lo, count = 0.0, int(rng.integers(2, 4))
    else:
        z_lo, count = under_top - rng.uniform(0.14, 0.20), 1
    lo, hi = (x_lo, y_lo, z_lo), (x_hi, y_hi, under_top)
    parts = [solid_part("drawer_unit", open_front_box(lo, hi, wall))]
    cavity_lo, cavity_hi = open_front_cavity(lo, hi, wall)
    gap = rng.uniform(0.002, 0.004)
    tray_wall = rng.uniform(0.012, 0.016)
    with_knobs = rng.random() < 0.7
    radius, length = rng.uniform(0.008, 0.013), rng.uniform(0.02, 0.03)
    x_mid = (x_lo + x_hi) / 2
    for i, (z0, z1) in enumerate(stack(rng, cavity_lo[2], cavity_hi[2], count, gap), start=1):
        drawer = tray((cavity_lo[0], y_lo, z0), (cavity_hi[0], cavity_hi[1], z1), tray_wall, tray_wall)
        parts.append(solid_part(f"drawer_{i}", drawer))
        if with_knobs:
            parts.append(knob(f"handle_{i}", x_mid, y_lo, (z0 + z1) / 2, radius, length))
    return parts, x_other


def _panel_desk(rng: np.random.Generator, width: float, depth: float, under_top: float) -> list[Part]:
    thickness = rng.uniform(0.018, 0.03)
    x_out = width / 2 - rng.uniform(0.0, 0.05)
    x_in = x_out - thickness
    y_lo, y_hi = -depth / 2 + rng.uniform(0.0, 0.05), depth / 2 - rng.uniform(0.0, 0.03)
    parts = [
        box_part("panel_left", (-x_out, y_lo, 0.0), (-x_in, y_hi, under_top)),
        box_part("panel_right", (x_in, y_lo, 0.0), (x_out, y_hi, under_top)),
    ]
    left, right = -x_in, x_in
    if rng.random() < 0.5:
        side = float(rng.choice((-1.0, 1.0)))
        unit, x_other = _drawer_unit(rng, side, side * x_in, y_lo, y_hi, under_top)
        parts += unit
        left, right = (x_other, right) if side < 0 else (left, x_other)
    if rng.random() < 0.6:
        panel_t = rng.uniform(0.012, 0.02)
        back = y_hi - rng.uniform(0.0, 0.05)
        parts.append(_modesty(rng, left, right, back - panel_t, back, under_top))
    return parts


def _leg_desk(rng: np.random.Generator, width: float, depth: float, under_top: float) -> list[Part]:
    leg = rng.uniform(0.04, 0.06)
    inset = rng.uniform(0.0, 0.05)
    grid = LegGrid.under(width / 2 - inset, depth / 2 - inset, leg, under_top)
    with_rails, with_unit, with_modesty = rng.random(3) < (0.5, 0.5, 0.6)
    round_legs = not (with_rails or with_unit or with_modesty)
    parts = grid.legs(round_legs)
    if with_rails:
        apron = rng.uniform(0.06, 0.10)
        thickness = rng.uniform(0.018, min(0.025, leg))
        parts += grid.cross_rails("rail", under_top - apron, under_top, thickness, rng.uniform(0.0, leg - thickness))
    left, right = grid.inner_x(0), grid.inner_x(1)
    if with_unit:
        side = float(rng.choice((-1.0, 1.0)))
        x_face = right if side > 0 else left
        unit, x_other = _drawer_unit(rng, side, x_face, grid.outer_y(0), grid.outer_y(1), under_top)
        parts += unit
        left, right = (x_other, right) if side < 0 else (left, x_other)
    if with_modesty:
        panel_t = rng.uniform(0.012, min(0.02, leg))
        back = grid.outer_y(1) - rng.uniform(0.0, leg - panel_t)
        parts.append(_modesty(rng, left, right, back - panel_t, back, under_top))
    return parts


def _modesty(rng: np.random.Generator, x_lo: float, x_hi: float, y_lo: float, y_hi: float, under_top: float) -> Part:
    """The modesty panel between ``x_lo`` and ``x_hi`` (the supports' faces), hanging from
    the top, 0.25-0.5 m tall."""
    height = rng.uniform(0.25, 0.5)
    return box_part("modesty_panel", (x_lo, y_lo, under_top - height), (x_hi, y_hi, under_top))


def build(rng: np.random.Generator) -> list[Part]:
    """A desk in metres (see the module docstring for dimensions and part names)."""
    width = rng.uniform(1.0, 1.8)
    depth = rng.uniform(0.55, 0.8)
    height = rng.uniform(0.72, 0.76)
    top_t = rng.uniform(0.02, 0.04)
    under_top = height - top_t
    support = _panel_desk if rng.random() < 0.5 else _leg_desk
    top = box_part("top", (-width / 2, -depth / 2, under_top), (width / 2, depth / 2, height))
    return [top] + support(rng, width, depth, under_top)


GENERATOR = ProceduralGenerator(name="desk", macro_category="furniture", build=build)
