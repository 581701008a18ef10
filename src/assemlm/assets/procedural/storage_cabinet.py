"""``storage_cabinet`` (furniture): a carcass with shelves behind 1-2 doors, or drawers.

Carcass (metres): 0.4-1.2 wide, 0.3-0.6 deep, 0.5-1.9 tall overall (0.5-1.2 with drawers);
``side_left`` / ``side_right`` full height, ``top`` and ``bottom`` between them, all
0.016-0.025 thick; a ``back`` panel 0.004-0.01 thick behind the whole carcass. Base: none,
a ``plinth`` (0.06-0.12 tall, set back 0-0.05 from the front) or four legs (0.08-0.18 tall,
square 0.03-0.05 or round) under the corners. Front: 0-3 ``shelf_*`` (0.016-0.025 thick,
set back 0-0.02) behind one ``door`` or ``door_left`` / ``door_right`` (0.016-0.022 thick,
overlaying the carcass front, a 2-4 mm gap between two doors), or 2-5 ``drawer_*`` (open
trays with 0.012-0.018 walls, touching both sides, resting on the bottom panel or 2-4 mm
above the drawer below). Doors and drawers may carry ``handle_*`` knobs (radius 0.008-0.015,
0.02-0.035 long). Front is -y; every part touches its neighbours face to face.

Parts: the five carcass panels, then shelves and doors (with handles) or drawers (with
handles), then the base: 6 to 19 parts.

Assembly order (explicit, :func:`assembly_order`): as a cabinet is built, the bottom, the sides,
the top, the back, then shelves or drawers, doors, handles, and the base under it. The contact
rule of DESIGN 3.3 would put the top last, into a zero-clearance pocket closed by the sides, the
back and the doors, where no straight path enters it.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._furniture import (
    box_part,
    knob,
    solid_part,
    spread,
    stack,
    tray,
    z_cylinder_part,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator

#: (name, sign of x, sign of y) of the base legs.
CORNERS = (("leg_front_left", -1, -1), ("leg_front_right", 1, -1), ("leg_back_left", -1, 1), ("leg_back_right", 1, 1))


def _base(rng: np.random.Generator, width: float, depth: float) -> tuple[float, list[Part]]:
    """The carcass's base: (height of the carcass bottom above the floor, base parts)."""
    kind = int(rng.integers(0, 3))
    if kind == 0:
        return 0.0, []
    if kind == 1:
        height = rng.uniform(0.06, 0.12)
        setback = rng.uniform(0.0, 0.05)
        return height, [box_part("plinth", (-width / 2, -depth / 2 + setback, 0.0), (width / 2, depth / 2, height))]
    height = rng.uniform(0.08, 0.18)
    leg = rng.uniform(0.03, 0.05)
    round_legs = rng.random() < 0.5
    parts = []
    for name, sx, sy in CORNERS:
        cx, cy = sx * (width / 2 - leg / 2), sy * (depth / 2 - leg / 2)
        if round_legs:
            parts.append(z_cylinder_part(name, (cx, cy), leg / 2, 0.0, height))
        else:
            parts.append(box_part(name, (cx - leg / 2, cy - leg / 2, 0.0), (cx + leg / 2, cy + leg / 2, height)))
    return height, parts


def _knob_params(rng: np.random.Generator) -> tuple[float, float]:
    return rng.uniform(0.008, 0.015), rng.uniform(0.02, 0.035)


def _doors(rng: np.random.Generator, width: float, front: float, z_lo: float, z_hi: float) -> list[Part]:
    """One or two overlay doors in front of the carcass (their backs on ``y = front``)."""
    thickness = rng.uniform(0.016, 0.022)
    y_lo = front - thickness
    with_knobs = rng.random() < 0.7
    radius, length = _knob_params(rng)
    z_knob = z_lo + rng.uniform(0.5, 0.7) * (z_hi - z_lo)
    margin = 2 * radius + 0.02
    if width < 0.6 or rng.random() < 0.3:
        parts = [box_part("door", (-width / 2, y_lo, z_lo), (width / 2, front, z_hi))]
        side = rng.choice((-1.0, 1.0))
        knobs = [("handle", side * (width / 2 - margin))]
    else:
        gap = rng.uniform(0.002, 0.004)
        parts = [
            box_part("door_left", (-width / 2, y_lo, z_lo), (-gap / 2, front, z_hi)),
            box_part("door_right", (gap / 2, y_lo, z_lo), (width / 2, front, z_hi)),
        ]
        knobs = [("handle_left", -gap / 2 - margin), ("handle_right", gap / 2 + margin)]
    if with_knobs:
        parts += [knob(name, x, y_lo, z_knob, radius, length) for name, x in knobs]
    return parts


def _shelves(
    rng: np.random.Generator,
    x_in: float,
    front: float,
    back: float,
    z_lo: float,
    z_hi: float,
) -> list[Part]:
    """0-3 shelves between the sides, evenly spaced (+-15 %) between bottom and top."""
    count = int(rng.integers(0, 4))
    thickness = rng.uniform(0.016, 0.025)
    setback = rng.uniform(0.0, 0.02)
    levels = spread(rng, z_lo, z_hi - thickness, count + 2, 0.15)[1:-1]
    return [
        box_part(f"shelf_{i}", (-x_in, front + setback, z), (x_in, back, z + thickness))
        for i, z in enumerate(levels, start=1)
    ]


def _drawers(rng: np.random.Generator, x_in: float, front: float, back: float, z_lo: float, z_hi: float) -> list[Part]:
    """2-5 stacked open trays filling the opening between the sides (touching them), the
    lowest on the bottom panel, 2-4 mm apart; each optionally with a centred knob."""
    count = int(rng.integers(2, 6))
    gap = rng.uniform(0.002, 0.004)
    wall = rng.uniform(0.012, 0.018)
    tray_back = back - rng.uniform(0.0, 0.03)
    with_knobs = rng.random() < 0.7
    radius, length = _knob_params(rng)
    parts = []
    for i, (lo, hi) in enumerate(stack(rng, z_lo, z_hi, count, gap), start=1):
        parts.append(solid_part(f"drawer_{i}", tray((-x_in, front, lo), (x_in, tray_back, hi), wall, wall)))
        if with_knobs:
            parts.append(knob(f"handle_{i}", 0.0, front, (lo + hi) / 2, radius, length))
    return parts


#: Assembly rank of each part name's stem (the name before its first ``_``); the base
#: (``plinth``, ``leg_*``) comes last. Parts of one rank keep their part order.
ASSEMBLY_RANKS = {"bottom": 0, "side": 1, "top": 2, "back": 3, "shelf": 4, "drawer": 4, "door": 5, "handle": 6}


def assembly_order(names: list[str]) -> list[int]:
    """Part indices in the order a cabinet is built (see the module docstring)."""
    ranks = [ASSEMBLY_RANKS.get(name.split("_")[0], len(ASSEMBLY_RANKS)) for name in names]
    return sorted(range(len(names)), key=lambda i: (ranks[i], i))


def build(rng: np.random.Generator) -> list[Part]:
    """A cabinet in metres (see the module docstring for dimensions and part names)."""
    with_drawers = rng.random() < 0.4
    width = rng.uniform(0.4, 1.2)
    depth = rng.uniform(0.3, 0.6)
    height = rng.uniform(0.5, 1.2 if with_drawers else 1.9)
    panel = rng.uniform(0.016, 0.025)
    back_t = rng.uniform(0.004, 0.01)
    base_h, parts = _base(rng, width, depth)
    front, back = -depth / 2, depth / 2 - back_t
    x_in = width / 2 - panel

    carcass = [
        box_part("side_left", (-width / 2, front, base_h), (-x_in, back, height)),
        box_part("side_right", (x_in, front, base_h), (width / 2, back, height)),
        box_part("top", (-x_in, front, height - panel), (x_in, back, height)),
        box_part("bottom", (-x_in, front, base_h), (x_in, back, base_h + panel)),
        box_part("back", (-width / 2, back, base_h), (width / 2, depth / 2, height)),
    ]
    inner_lo, inner_hi = base_h + panel, height - panel
    if with_drawers:
        carcass += _drawers(rng, x_in, front, back, inner_lo, inner_hi)
    else:
        carcass += _shelves(rng, x_in, front, back, inner_lo, inner_hi)
        carcass += _doors(rng, width, front, base_h, height)
    return carcass + parts


GENERATOR = ProceduralGenerator(name="storage_cabinet", macro_category="furniture", build=build, order=assembly_order)
