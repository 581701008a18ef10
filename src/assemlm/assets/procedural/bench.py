"""``bench`` (furniture): a long seat on legs or on two end panels, optional backrest.

Dimensions (metres): 0.9-1.8 long, 0.30-0.45 deep, seat top 0.40-0.48 above the floor,
seat 0.025-0.05 thick, either one board ``seat`` or 2-5 ``seat_slat_*`` with 5-15 mm gaps.

- ``legs`` (60 %): square legs 0.04-0.07 across, inset 0-0.05 (and under half a slat
  depth, so the outer slats rest on the legs), a middle pair when longer than 1.3 m (half
  the time); aprons 0.05-0.10 tall right under the seat (always across the depth, where the
  slats rest, and along the length 70 % of the time); optional ``stretcher_*`` across the
  depth 0.08-0.16 above the floor.
- ``panels`` (40 %): two end panels ``end_left`` / ``end_right`` 0.02-0.04 thick, set in
  0-0.1 from the seat ends and 0-0.03 from its front and back, with a ``stretcher``
  (0.04-0.08 tall) or a lower ``shelf`` (0.015-0.025 thick) between them, 0.08-0.20 above
  the floor.

Backrest (35 %): ``back_post_left`` / ``back_post_right`` (0.03-0.05 across, 0.30-0.45
tall) standing on the back of the seat and a ``backrest`` board (0.08-0.20 tall) between
them. Front is -y; every part touches its neighbours face to face. Parts: 4 to 24.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._furniture import LegGrid, box_part
from assemlm.assets.procedural.base import Part, ProceduralGenerator


def _seat(
    rng: np.random.Generator, length: float, depth: float, z_lo: float, z_hi: float, slats: bool
) -> tuple[list[Part], float]:
    """The seat board or slats; returns them and the depth (m) of one slat (of the board)."""
    if not slats:
        board = box_part("seat", (-length / 2, -depth / 2, z_lo), (length / 2, depth / 2, z_hi))
        return [board], depth
    count = int(rng.integers(2, 6))
    gap = rng.uniform(0.005, 0.015)
    slat = (depth - (count - 1) * gap) / count
    parts = []
    for i in range(count):
        y_lo = -depth / 2 + i * (slat + gap)
        y_hi = depth / 2 if i == count - 1 else y_lo + slat
        parts.append(box_part(f"seat_slat_{i + 1}", (-length / 2, y_lo, z_lo), (length / 2, y_hi, z_hi)))
    return parts, slat


def _backrest(
    rng: np.random.Generator, x_out: float, depth: float, seat_top: float, support_depth: float
) -> list[Part]:
    """Two posts on the back of the seat with their outer faces at ``|x| = x_out`` and a board
    between them; the posts are at most ``support_depth`` deep so they stand on the seat."""
    post = rng.uniform(0.03, 0.05)
    post_d = min(post, support_depth)
    height = rng.uniform(0.30, 0.45)
    board_h = rng.uniform(0.08, 0.20)
    board_t = rng.uniform(0.015, post_d)
    top = seat_top + height
    y_hi = depth / 2
    y_mid = y_hi - post_d / 2
    inner = x_out - post
    return [
        box_part("back_post_left", (-x_out, y_hi - post_d, seat_top), (-inner, y_hi, top)),
        box_part("back_post_right", (inner, y_hi - post_d, seat_top), (x_out, y_hi, top)),
        box_part("backrest", (-inner, y_mid - board_t / 2, top - board_h), (inner, y_mid + board_t / 2, top)),
    ]


def _leg_frame(
    rng: np.random.Generator, length: float, depth: float, seat_bottom: float, max_inset: float
) -> tuple[list[Part], float]:
    """Legs, aprons and stretchers; returns them and the |x| of the outer leg faces. The legs
    are set in at most ``max_inset`` (m) so the front and back slats rest on them."""
    leg = rng.uniform(0.04, 0.07)
    inset = rng.uniform(0.0, max_inset)
    columns = 3 if length > 1.3 and rng.random() < 0.5 else 2
    grid = LegGrid.under(length / 2 - inset, depth / 2 - inset, leg, seat_bottom, columns)
    apron = rng.uniform(0.05, 0.10)
    thickness = rng.uniform(0.018, min(0.03, leg))
    rail_inset = rng.uniform(0.0, leg - thickness)
    parts = grid.legs()
    parts += grid.cross_rails("rail", seat_bottom - apron, seat_bottom, thickness, rail_inset)
    if rng.random() < 0.7:
        parts += grid.long_rails("rail", seat_bottom - apron, seat_bottom, thickness, rail_inset)
    if rng.random() < 0.5:
        z = rng.uniform(0.08, 0.16)
        size = rng.uniform(0.02, min(leg, 0.05))  # tops below 0.21 m, under the aprons
        parts += grid.cross_rails("stretcher", z, z + size, size, (leg - size) / 2)
    return parts, length / 2 - inset


def _panel_frame(
    rng: np.random.Generator, length: float, depth: float, seat_bottom: float, max_inset: float
) -> tuple[list[Part], float]:
    """Two end panels joined by a stretcher or a shelf; returns them and |x| of their outer
    faces. The panels are set in from the front and back by at most ``max_inset`` (m)."""
    thickness = rng.uniform(0.02, 0.04)
    x_out = length / 2 - rng.uniform(0.0, 0.1)
    x_in = x_out - thickness
    y_half = depth / 2 - rng.uniform(0.0, max_inset)
    parts = [
        box_part("end_left", (-x_out, -y_half, 0.0), (-x_in, y_half, seat_bottom)),
        box_part("end_right", (x_in, -y_half, 0.0), (x_out, y_half, seat_bottom)),
    ]
    z = rng.uniform(0.08, 0.20)
    if rng.random() < 0.5:
        height = rng.uniform(0.04, 0.08)
        half = rng.uniform(0.01, 0.02)
        parts.append(box_part("stretcher", (-x_in, -half, z), (x_in, half, z + height)))
    else:
        shelf_t = rng.uniform(0.015, 0.025)
        parts.append(box_part("shelf", (-x_in, -y_half, z), (x_in, y_half, z + shelf_t)))
    return parts, x_out


def build(rng: np.random.Generator) -> list[Part]:
    """A bench in metres (see the module docstring for dimensions and part names)."""
    length = rng.uniform(0.9, 1.8)
    depth = rng.uniform(0.30, 0.45)
    seat_top = rng.uniform(0.40, 0.48)
    seat_t = rng.uniform(0.025, 0.05)
    seat_bottom = seat_top - seat_t
    seat, slat_depth = _seat(rng, length, depth, seat_bottom, seat_top, slats=rng.random() < 0.4)
    if rng.random() < 0.6:
        frame, max_inset = _leg_frame, min(0.05, slat_depth / 2)
    else:
        frame, max_inset = _panel_frame, min(0.03, slat_depth / 2)
    parts, x_out = frame(rng, length, depth, seat_bottom, max_inset)
    parts = seat + parts
    if rng.random() < 0.35:
        parts += _backrest(rng, x_out, depth, seat_top, slat_depth)
    return parts


GENERATOR = ProceduralGenerator(name="bench", macro_category="furniture", build=build)
