"""``cup_saucer`` (daily): a cup with a handle standing in the central recess of a saucer.

The saucer is a solid dish: a flat-bottomed recess, a flat ring around it, and a top surface
rising to the rim. The cup is hollow above a solid foot; its foot stands on the recess floor
with the recess wall clearing it by the clearance; its body flares out above the saucer and
its D-shaped handle stays above the saucer's rim.

Dimensions (metres, drawn uniformly): saucer radius 0.065-0.090, height 0.015-0.025, floor
0.003-0.005 thick, recess 0.003-0.005 deep, flat ring 0.006-0.010 wide, rim 0.003-0.004
thick; cup foot radius 0.020-0.028, foot 0.002-0.004 taller than the recess, body base
0.002-0.005 wider than the foot, top radius 0.035-0.045, height 0.068-0.095, wall
0.0025-0.004; handle tube radius 0.003-0.005, 0.002-0.006 out from the body; clearance
0.0003-0.0008.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    lathe,
    loop_handle,
    radial_offset,
    vessel,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh

#: Segments of the saucer and the cup (same vertex angles: the foot's clearance is exact).
SEGMENTS = 64


def design(rng: np.random.Generator) -> Design:
    """Parts ``saucer`` and ``cup`` (see the module docstring for the ranges)."""
    saucer_r, saucer_h = rng.uniform(0.065, 0.090), rng.uniform(0.015, 0.025)
    floor_t, recess_d = rng.uniform(0.003, 0.005), rng.uniform(0.003, 0.005)
    ring_w, rim_t = rng.uniform(0.006, 0.010), rng.uniform(0.003, 0.004)
    foot_r, foot_extra = rng.uniform(0.020, 0.028), rng.uniform(0.002, 0.004)
    base_dr, top_r = rng.uniform(0.002, 0.005), rng.uniform(0.035, 0.045)
    cup_h, wall = rng.uniform(0.068, 0.095), rng.uniform(0.0025, 0.004)
    tube_r, reach = rng.uniform(0.003, 0.005), rng.uniform(0.002, 0.006)
    clearance = rng.uniform(0.0003, 0.0008)

    recess_r = foot_r + radial_offset(clearance, SEGMENTS)
    z_well = floor_t + recess_d
    saucer = lathe(
        [
            (0.0, 0.0),
            (recess_r + ring_w, 0.0),
            (saucer_r, saucer_h - rim_t),
            (saucer_r, saucer_h),
            (recess_r + ring_w, z_well),
            (recess_r, z_well),
            (recess_r, floor_t),
            (0.0, floor_t),
        ],
        SEGMENTS,
    )

    z0 = floor_t  # the cup stands on the recess floor
    foot_top = z0 + recess_d + foot_extra
    base_r = foot_r + base_dr
    profile = [(0.0, z0), (foot_r, z0), (foot_r, foot_top), (base_r, foot_top), (top_r, z0 + cup_h), (0.0, z0 + cup_h)]

    def outer_r(z: float) -> float:
        return float(np.interp(z, [foot_top, z0 + cup_h], [base_r, top_r]))

    z_low = max(z0 + 0.3 * cup_h, saucer_h + tube_r + 0.003)
    z_high = z0 + cup_h - tube_r - 0.006
    handle = loop_handle(
        max(outer_r(z_low), outer_r(z_high)),
        z_low,
        z_high,
        tube_r,
        (outer_r(z_low) - wall - 0.001, outer_r(z_high) - wall - 0.001),
        reach,
    )
    cup = vessel(profile, wall, SEGMENTS, cavity_from=foot_top, attachments=(handle,))

    return Design(
        parts=[("saucer", to_trimesh(saucer)), ("cup", to_trimesh(cup))],
        fits=(band_fit("cup", "saucer", floor_t, z_well, clearance),),
        rests=(("cup", "saucer"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``saucer`` and ``cup`` in metres, assembled (cup standing in the recess)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="cup_saucer", macro_category="daily", build=build)
