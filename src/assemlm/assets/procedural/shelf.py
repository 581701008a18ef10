"""``shelf`` (furniture): a bookshelf of two sides, 2-5 shelves, a back and an optional top.

Dimensions (metres): 0.4-1.2 wide, 0.25-0.40 deep, 0.8-2.0 tall overall. ``side_left`` /
``side_right`` 0.016-0.025 thick; ``back`` 0.003-0.008 thick behind the sides and shelves;
``shelf_1`` .. ``shelf_k`` (k 2-5, 0.016-0.03 thick, set back 0-0.02) between the sides,
the lowest 0-0.10 above the floor, evenly spaced +-10 %, the highest flush with the sides'
tops when there is no top; optional ``top`` board (60 %, 0.018-0.03 thick) resting on the
sides and the back, overhanging 0-0.02 at the ends and front; optional ``plinth`` (50 %
when the lowest shelf is 0.05 or more up) under the lowest shelf, between the sides. Front
is -y; parts touch face to face. Parts: 5 to 10.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._furniture import box_part, spread
from assemlm.assets.procedural.base import Part, ProceduralGenerator


def build(rng: np.random.Generator) -> list[Part]:
    """A bookshelf in metres (see the module docstring for dimensions and part names)."""
    width = rng.uniform(0.4, 1.2)
    depth = rng.uniform(0.25, 0.40)
    height = rng.uniform(0.8, 2.0)
    side_t = rng.uniform(0.016, 0.025)
    back_t = rng.uniform(0.003, 0.008)
    shelf_t = rng.uniform(0.016, 0.03)
    count = int(rng.integers(2, 6))
    kick = rng.uniform(0.0, 0.10)
    with_top = rng.random() < 0.6
    top_t = rng.uniform(0.018, 0.03)
    sides_top = height - top_t if with_top else height
    front, back = -depth / 2, depth / 2 - back_t
    x_in = width / 2 - side_t

    parts = [
        box_part("side_left", (-width / 2, front, 0.0), (-x_in, back, sides_top)),
        box_part("side_right", (x_in, front, 0.0), (width / 2, back, sides_top)),
        box_part("back", (-width / 2, back, 0.0), (width / 2, depth / 2, sides_top)),
    ]
    # with a top the highest level is left free: the top board takes its place
    levels = spread(rng, kick, sides_top - shelf_t, count + int(with_top), 0.1)[:count]
    setback = rng.uniform(0.0, 0.02)
    parts += [
        box_part(f"shelf_{i}", (-x_in, front + setback, z), (x_in, back, z + shelf_t))
        for i, z in enumerate(levels, start=1)
    ]
    if with_top:
        overhang, overhang_front = rng.uniform(0.0, 0.02, size=2)
        parts.append(
            box_part(
                "top",
                (-width / 2 - overhang, front - overhang_front, sides_top),
                (width / 2 + overhang, depth / 2, height),
            )
        )
    if kick >= 0.05 and rng.random() < 0.5:
        plinth_t = rng.uniform(0.016, 0.02)
        y_lo = front + setback + rng.uniform(0.0, 0.03)
        parts.append(box_part("plinth", (-x_in, y_lo, 0.0), (x_in, y_lo + plinth_t, kick)))
    return parts


GENERATOR = ProceduralGenerator(name="shelf", macro_category="furniture", build=build)
