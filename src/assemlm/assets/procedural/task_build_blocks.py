"""``build_blocks`` (daily; real task, DESIGN 9): a toy block chair.

Parts, in the explicit assembly order: ``base`` (four legs joined under a top slab, with four
round pegs 0.5 cm in diameter standing on it, one above each leg), ``seat`` (a slab with four
blind holes in its underside, resting on the base's top face with the pegs inside the holes:
the paper's "seat onto four 0.5 cm pegs at once") and ``backrest`` (a slab standing on the
seat's back edge).

The peg diameter is the paper's and exact in every instance. The holes are 0.6 cm across
(0.05 cm radial clearance, about the 1 mm total clearance DESIGN 9 plans for pybullet) and
0.1 cm deeper than the pegs are tall, so the seat rests on the base's face, not on the pegs.
Pegs and holes are coaxial 48-gons with the same phase (the peg stays strictly inside).
Unstated sizes (:class:`BlocksDims`) are jittered by up to ±5%. Front is -y. Metres, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assemlm.assets.procedural._tasks import build_order, jittered
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh, z_cylinder

#: Peg diameter (m; paper: 0.5 cm).
PEG_DIAMETER = 0.005
#: Hole diameter (m): the peg plus 0.05 cm radial clearance.
HOLE_DIAMETER = 0.006
#: How much deeper a hole is than a peg is tall (m).
HOLE_EXTRA_DEPTH = 0.001
#: (sign of x, sign of y) of each leg and peg.
CORNERS = ((-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0))


@dataclass(frozen=True)
class BlocksDims:
    """Sizes the paper does not state (m)."""

    width: float = 0.064  # square footprint of base and seat; backrest width
    base_height: float = 0.04
    leg: float = 0.016  # square leg side
    base_top: float = 0.012  # thickness of the slab joining the legs
    peg_height: float = 0.008
    seat_thickness: float = 0.012
    backrest_depth: float = 0.016
    backrest_height: float = 0.056


def peg_centres(dims: BlocksDims) -> list[tuple[float, float]]:
    """(x, y) of the four peg (and hole) axes, above the legs' centres (m)."""
    a = dims.width / 2 - dims.leg / 2
    return [(sx * a, sy * a) for sx, sy in CORNERS]


def base(dims: BlocksDims):
    """Legs and top slab (a block with two crossing tunnels) plus the four pegs."""
    half, h = dims.width / 2, dims.base_height
    solid = box((-half, -half, 0.0), (half, half, h))
    gap, under = half - dims.leg, h - dims.base_top
    solid -= box((-gap, -half - 0.01, -0.01), (gap, half + 0.01, under))
    solid -= box((-half - 0.01, -gap, -0.01), (half + 0.01, gap, under))
    for x, y in peg_centres(dims):
        # each peg reaches 1 mm into the slab so the union is one solid
        solid += z_cylinder(PEG_DIAMETER / 2, dims.peg_height + 0.001, (x, y, h - 0.001))
    return solid


def seat(dims: BlocksDims):
    """The seat slab on the base's top face, with a blind hole over each peg."""
    half, z0 = dims.width / 2, dims.base_height
    solid = box((-half, -half, z0), (half, half, z0 + dims.seat_thickness))
    depth = dims.peg_height + HOLE_EXTRA_DEPTH
    for x, y in peg_centres(dims):
        solid -= z_cylinder(HOLE_DIAMETER / 2, depth + 0.001, (x, y, z0 - 0.001))
    return solid


def backrest(dims: BlocksDims):
    """The backrest slab standing on the seat's top face along its back (+y) edge."""
    half, z0 = dims.width / 2, dims.base_height + dims.seat_thickness
    return box((-half, half - dims.backrest_depth, z0), (half, half, z0 + dims.backrest_height))


def build(rng: np.random.Generator | None) -> list[Part]:
    """Parts ``base``, ``seat``, ``backrest`` (metres); ``rng=None``: the paper-like chair."""
    dims = jittered(BlocksDims(), rng)
    return [
        ("base", to_trimesh(base(dims))),
        ("seat", to_trimesh(seat(dims))),
        ("backrest", to_trimesh(backrest(dims))),
    ]


GENERATOR = ProceduralGenerator(
    exact_first_instance=True, name="build_blocks", macro_category="daily", build=build, order=build_order
)
