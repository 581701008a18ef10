"""``chair`` (furniture): a seat on four legs with a backrest, optional aprons, stretchers
and armrests.

Dimensions (metres): seat 0.40-0.52 wide, 0.38-0.50 deep, its top 0.42-0.48 above the
floor, 0.02-0.05 thick; legs 0.028-0.05 across (square, or round when the chair has no
rails), inset 0-0.03 from the seat edge. Backrest: either one panel 0.018-0.03 thick and
0.30-0.45 tall standing on the back edge of the seat, or two back posts 0.025-0.04 across
and 0.35-0.50 tall on the seat's back corners with 1-3 slats (up to 0.12 tall) between them
and, optionally, two arms (an arm post 0.20-0.26 tall on the seat and an armrest from it
to the back post). Aprons under the seat 0.04-0.08 tall; side stretchers 0.08-0.16 above
the floor (a front one a little higher, still below the aprons). Front is -y, left is
-x; every part touches its neighbours face to face.

Parts: ``seat``, ``leg_front_left`` .. ``leg_back_right``, optional ``rail_front`` /
``rail_back`` / ``rail_left`` / ``rail_right``, optional ``stretcher_left`` /
``stretcher_right`` (and ``stretcher_front``), then ``backrest`` or ``back_post_left``,
``back_post_right``, ``backrest_slat_1`` ..; optional ``arm_post_left``, ``armrest_left``,
``arm_post_right``, ``armrest_right``: 6 to 21 parts.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._furniture import LegGrid, box_part, spread
from assemlm.assets.procedural.base import Part, ProceduralGenerator

SIDES = (("left", -1.0), ("right", 1.0))


def _backrest_panel(rng: np.random.Generator, width: float, depth: float, seat_top: float) -> list[Part]:
    """One board standing on the seat's back edge, full seat width or a little narrower."""
    thickness = rng.uniform(0.018, 0.03)
    height = rng.uniform(0.30, 0.45)
    half = width / 2 - rng.uniform(0.0, 0.03)
    y_hi = depth / 2
    return [box_part("backrest", (-half, y_hi - thickness, seat_top), (half, y_hi, seat_top + height))]


def _backrest_posts(
    rng: np.random.Generator, width: float, depth: float, seat_top: float, with_arms: bool
) -> list[Part]:
    """Two back posts on the seat's back corners, 1-3 slats between them, optional arms."""
    post = rng.uniform(0.025, 0.04)
    height = rng.uniform(0.35, 0.50)
    top = seat_top + height
    y_hi, y_lo = depth / 2, depth / 2 - post
    inner = width / 2 - post
    parts = [
        box_part(
            f"back_post_{side}",
            (min(s * inner, s * width / 2), y_lo, seat_top),
            (max(s * inner, s * width / 2), y_hi, top),
        )
        for side, s in SIDES
    ]
    n_slats = int(rng.integers(1, 4))
    slat_t = rng.uniform(0.012, post)
    lowest = seat_top + rng.uniform(0.08, 0.15)
    # at most half of the slat zone per slat: neighbours stay apart after the jitter
    slat_h = min(rng.uniform(0.04, 0.12), (top - lowest) / (2 * n_slats))
    y_mid = (y_lo + y_hi) / 2
    for i, z in enumerate(spread(rng, top - slat_h, lowest, n_slats, 0.2), start=1):
        parts.append(
            box_part(f"backrest_slat_{i}", (-inner, y_mid - slat_t / 2, z), (inner, y_mid + slat_t / 2, z + slat_h))
        )
    if with_arms:
        parts += _arms(rng, width, depth, seat_top, post, min(height - 0.04, 0.26))
    return parts


def _arms(
    rng: np.random.Generator,
    width: float,
    depth: float,
    seat_top: float,
    post: float,
    max_height: float,
) -> list[Part]:
    """Per side an arm post standing on the seat near its front and an armrest on it reaching
    back to the back post's front face; both as wide as the back post."""
    arm_height = rng.uniform(0.20, max_height)
    arm_t = rng.uniform(0.02, 0.035)
    post_front = -depth / 2 + rng.uniform(0.03, 0.08)
    post_depth = rng.uniform(0.025, 0.04)
    rest_front = post_front - rng.uniform(0.0, 0.03)
    back_face = depth / 2 - post
    parts = []
    for side, s in SIDES:
        x_lo, x_hi = sorted((s * (width / 2 - post), s * width / 2))
        parts.append(
            box_part(
                f"arm_post_{side}", (x_lo, post_front, seat_top), (x_hi, post_front + post_depth, seat_top + arm_height)
            )
        )
        parts.append(
            box_part(
                f"armrest_{side}",
                (x_lo, rest_front, seat_top + arm_height),
                (x_hi, back_face, seat_top + arm_height + arm_t),
            )
        )
    return parts


def _under_seat(rng: np.random.Generator, grid: LegGrid) -> list[Part]:
    """Optional aprons right under the seat and stretchers low between the legs."""
    parts: list[Part] = []
    top = grid.height
    thickness = rng.uniform(0.015, min(0.025, grid.leg))
    inset = rng.uniform(0.0, grid.leg - thickness)
    if rng.random() < 0.6:
        apron = rng.uniform(0.04, 0.08)
        parts += grid.long_rails("rail", top - apron, top, thickness, inset)
        parts += grid.cross_rails("rail", top - apron, top, thickness, inset)
    if rng.random() < 0.4:
        z = rng.uniform(0.08, 0.16)
        size = rng.uniform(0.015, min(grid.leg, 0.035))
        parts += grid.cross_rails("stretcher", z, z + size, size, (grid.leg - size) / 2)
        if rng.random() < 0.5:
            z_front = rng.uniform(z + size + 0.02, z + size + 0.05)  # below the aprons
            parts += grid.long_rails("stretcher", z_front, z_front + size, size, (grid.leg - size) / 2, rows=(0,))
    return parts


def build(rng: np.random.Generator) -> list[Part]:
    """A chair in metres (see the module docstring for the dimensions and part names)."""
    width = rng.uniform(0.40, 0.52)
    depth = rng.uniform(0.38, 0.50)
    seat_top = rng.uniform(0.42, 0.48)
    seat_t = rng.uniform(0.02, 0.05)
    leg = rng.uniform(0.028, 0.05)
    inset = rng.uniform(0.0, 0.03)
    grid = LegGrid.under(width / 2 - inset, depth / 2 - inset, leg, seat_top - seat_t)
    round_legs = rng.random() < 0.3

    parts = [box_part("seat", (-width / 2, -depth / 2, seat_top - seat_t), (width / 2, depth / 2, seat_top))]
    parts += grid.legs(round_legs)
    if not round_legs:
        parts += _under_seat(rng, grid)
    if rng.random() < 0.4:
        parts += _backrest_panel(rng, width, depth, seat_top)
    else:
        parts += _backrest_posts(rng, width, depth, seat_top, with_arms=rng.random() < 0.3)
    return parts


GENERATOR = ProceduralGenerator(name="chair", macro_category="furniture", build=build)
