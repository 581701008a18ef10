"""``postbox_letter`` (daily): a letter half pushed through the front slot of a wall post box.

The post box is a closed hollow rounded box (standing, front face at -y) with a horizontal
letter slot in its front, a rain hood above the slot and a door panel below it. The letter (a
thick envelope: a flat slab with rounded corners) lies horizontally in the slot, partly
inside; the slot clears its faces by the clearance and its sides by at least as much; it
touches nothing. The insertion axis is y.

Dimensions (metres, drawn uniformly): box 0.26-0.34 (x) x 0.12-0.18 (y) x 0.30-0.40 (z),
walls 0.003-0.006, corner radius 0.006-0.015; slot at 0.65-0.80 of the height; letter
0.11-0.16 wide, 0.14-0.20 long, 0.002-0.006 thick, 0.35-0.55 of its length inside (less if the
box is shallower); clearance 0.0003-0.0010 (faces), clearance to 0.004 (sides).
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    hollow_box,
    rounded_box,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh


def design(rng: np.random.Generator) -> Design:
    """Parts ``postbox`` and ``letter`` (see the module docstring for the ranges)."""
    width, depth, height = rng.uniform([0.26, 0.12, 0.30], [0.34, 0.18, 0.40])
    wall, corner = rng.uniform(0.003, 0.006), rng.uniform(0.006, 0.015)
    slot_z = rng.uniform(0.65, 0.80) * height
    letter_w, letter_l, letter_t = rng.uniform([0.11, 0.14, 0.002], [0.16, 0.20, 0.006])
    inside = min(rng.uniform(0.35, 0.55) * letter_l, depth - 2 * wall - 0.01)
    clearance = rng.uniform(0.0003, 0.0010)
    side_gap = rng.uniform(clearance, 0.004)

    front = -depth / 2
    half_len, half_h = letter_w / 2 + side_gap, letter_t / 2 + clearance
    postbox = hollow_box(width, depth, height, wall, corner)
    postbox -= box((-half_len, front - 0.01, slot_z - half_h), (half_len, front + wall + 0.01, slot_z + half_h))
    hood_z = slot_z + half_h + 0.004
    postbox += box((-half_len - 0.01, front - 0.012, hood_z), (half_len + 0.01, front + 0.001, hood_z + 0.004))
    door_top = slot_z - half_h - 0.03
    postbox += box((-width / 2 + 0.02, front - 0.002, 0.03), (width / 2 - 0.02, front + 0.001, door_top))

    y_back = front + wall + inside  # the letter's inner end
    letter = rounded_box(
        letter_w, letter_l, slot_z - letter_t / 2, slot_z + letter_t / 2, 0.003, centre=(0.0, y_back - letter_l / 2)
    )

    return Design(
        parts=[("postbox", to_trimesh(postbox)), ("letter", to_trimesh(letter))],
        fits=(band_fit("letter", "postbox", front, front + wall, clearance, axis="y"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``postbox`` and ``letter`` in metres, assembled (letter half inserted)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="postbox_letter", macro_category="daily", build=build)
