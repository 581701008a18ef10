"""``store_cans`` (daily; real task, DESIGN 9): four identical cans stored in a basket.

Paper sizes, kept exact in every instance: cans 7 cm in diameter, compartments 7.5 x 7.5 cm
(inside), so a centred can has 0.25 cm of clearance on each side. The basket is a 2 x 2 grid of
compartments (a floor, four outer walls and two crossing dividers); each can stands on the
floor at the centre of its compartment.

Parts: ``basket``, then ``can_0`` .. ``can_3`` by compartment: front-left, front-right,
back-left, back-right (front is -y, left is -x). The explicit order is that part order (the
cans tie in height, so the contact order would rest on the index tie-break alone). Unstated
sizes (:class:`CansDims`) are jittered by up to ±5% (the four cans stay identical). Metres,
z up; the can is a 48-gon with vertices on the x and y axes, so it spans exactly 7 cm in x
and y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assemlm.assets.procedural._tasks import build_order, jittered
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh, z_cylinder

#: Can diameter (m; paper: 7 cm).
CAN_DIAMETER = 0.07
#: Inside side of a square compartment (m; paper: 7.5 cm).
COMPARTMENT = 0.075
#: (name suffix, sign of x, sign of y) of each compartment, in part order.
COMPARTMENTS = (
    ("front_left", -1.0, -1.0),
    ("front_right", 1.0, -1.0),
    ("back_left", -1.0, 1.0),
    ("back_right", 1.0, 1.0),
)


@dataclass(frozen=True)
class CansDims:
    """Sizes the paper does not state (m)."""

    wall: float = 0.004  # outer walls and dividers
    floor: float = 0.005
    basket_height: float = 0.08  # floor bottom to wall top
    can_height: float = 0.122


def compartment_centre(dims: CansDims, sx: float, sy: float) -> tuple[float, float]:
    """(x, y) of the centre of the compartment on side (sx, sy) (m); dividers lie on x = 0 and
    y = 0."""
    offset = dims.wall / 2 + COMPARTMENT / 2
    return sx * offset, sy * offset


def basket(dims: CansDims):
    """Floor, outer walls and dividers as one solid: a block minus the four compartments."""
    half = dims.wall * 1.5 + COMPARTMENT
    solid = box((-half, -half, 0.0), (half, half, dims.basket_height))
    for _, sx, sy in COMPARTMENTS:
        cx, cy = compartment_centre(dims, sx, sy)
        solid -= box(
            (cx - COMPARTMENT / 2, cy - COMPARTMENT / 2, dims.floor),
            (cx + COMPARTMENT / 2, cy + COMPARTMENT / 2, dims.basket_height + 0.01),
        )
    return solid


def build(rng: np.random.Generator | None) -> list[Part]:
    """Parts ``basket``, ``can_0`` .. ``can_3`` (metres); ``rng=None``: the paper's object."""
    dims = jittered(CansDims(), rng)
    parts: list[Part] = [("basket", to_trimesh(basket(dims)))]
    for i, (_, sx, sy) in enumerate(COMPARTMENTS):
        cx, cy = compartment_centre(dims, sx, sy)
        can = z_cylinder(CAN_DIAMETER / 2, dims.can_height, (cx, cy, dims.floor))
        parts.append((f"can_{i}", to_trimesh(can)))
    return parts


GENERATOR = ProceduralGenerator(
    exact_first_instance=True, name="store_cans", macro_category="daily", build=build, order=build_order
)
