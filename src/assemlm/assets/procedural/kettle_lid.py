"""``kettle_lid`` (daily): a lid on the top opening of a kettle with a spout and a handle.

The kettle is a hollow body of revolution (bulging belly, shoulder curving in to a short
neck) with a tapered hollow spout rising on the +x side and a D-shaped handle on the -x side.
The lid's flange rests on the neck's top; its lip hangs inside the neck with the clearance; a
knob sits on its dome.

Dimensions (metres, drawn uniformly): belly radius 0.075-0.105 at 0.30-0.45 of the shoulder
height, base radius 0.80-0.95 of the belly, shoulder height 0.13-0.20, wall 0.0015-0.0025;
opening radius 0.035-0.050, neck wall 0.003-0.005, neck 0.012-0.020 high; spout base radius
0.012-0.018 at 0.25-0.40 of the shoulder height, tip radius 0.005-0.008, 35-50 degrees from
vertical, tip 0.005-0.020 under the shoulder; handle tube radius 0.006-0.009, 0.010-0.020 out;
lid flange 0.002-0.005 past the neck, 0.0015-0.0025 thick, dome 0.005-0.015 high, lip
0.0015-0.0025 thick, 0.006 to min(0.012, neck - 0.002) deep, knob radius 0.006-0.010,
0.010-0.020 high; clearance 0.0003-0.0008.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural._daily import (
    SEGMENTS,
    Design,
    band_fit,
    drop_in_lid,
    loop_handle,
    radial_offset,
    vessel,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh

#: Points per curved stretch of the body profile.
CURVE_POINTS = 8
#: Wall thickness (m) of the spout.
SPOUT_WALL = 0.002


def body_radius(
    z: np.ndarray | float, base_r: float, belly_r: float, belly_z: float, neck_r: float, shoulder_z: float
) -> np.ndarray:
    """Outer radius (m) of the body at height ``z``: a sine swell from the base to the belly,
    then a cosine fall to the neck radius at the shoulder."""
    z = np.asarray(z, dtype=np.float64)
    rise = base_r + (belly_r - base_r) * np.sin(np.pi / 2 * np.clip(z / belly_z, 0, 1))
    fall = neck_r + (belly_r - neck_r) * np.cos(np.pi / 2 * np.clip((z - belly_z) / (shoulder_z - belly_z), 0, 1))
    return np.where(z <= belly_z, rise, fall)


def spout(start: np.ndarray, tilt_deg: float, length: float, base_r: float, tip_r: float, hollow: bool) -> Manifold:
    """A frustum from ``start`` (3,) tilted ``tilt_deg`` from +z towards +x; ``hollow=True``
    gives its bore instead (``SPOUT_WALL`` thinner, poking out of both ends)."""
    if hollow:
        solid = Manifold.cylinder(
            length + 0.01, base_r - SPOUT_WALL, tip_r - SPOUT_WALL * 0.6, circular_segments=24
        ).translate((0.0, 0.0, -0.005))
    else:
        solid = Manifold.cylinder(length, base_r, tip_r, circular_segments=24)
    return solid.rotate((0.0, tilt_deg, 0.0)).translate(tuple(start))


def design(rng: np.random.Generator) -> Design:
    """Parts ``kettle`` and ``lid`` (see the module docstring for the ranges)."""
    belly_r, belly_frac = rng.uniform(0.075, 0.105), rng.uniform(0.30, 0.45)
    base_r, shoulder_z = rng.uniform(0.80, 0.95) * belly_r, rng.uniform(0.13, 0.20)
    wall = rng.uniform(0.0015, 0.0025)
    open_r, neck_wall, neck_h = (rng.uniform(0.035, 0.050), rng.uniform(0.003, 0.005), rng.uniform(0.012, 0.020))
    spout_r, spout_frac, tip_r = (rng.uniform(0.012, 0.018), rng.uniform(0.25, 0.40), rng.uniform(0.005, 0.008))
    tilt, tip_drop = rng.uniform(35.0, 50.0), rng.uniform(0.005, 0.020)
    tube_r, reach = rng.uniform(0.006, 0.009), rng.uniform(0.010, 0.020)
    overhang, lid_t, dome_h = (rng.uniform(0.002, 0.005), rng.uniform(0.0015, 0.0025), rng.uniform(0.005, 0.015))
    lip_wall = rng.uniform(0.0015, 0.0025)
    lip_depth = rng.uniform(0.006, min(0.012, neck_h - 0.002))
    knob_r, knob_h = rng.uniform(0.006, 0.010), rng.uniform(0.010, 0.020)
    clearance = rng.uniform(0.0003, 0.0008)

    neck_r = open_r + neck_wall
    belly_z = belly_frac * shoulder_z
    z_top = shoulder_z + neck_h

    def radius_at(z: float) -> float:
        return float(body_radius(z, base_r, belly_r, belly_z, neck_r, shoulder_z))

    heights = np.concatenate(
        [np.linspace(0.004, belly_z, CURVE_POINTS), np.linspace(belly_z, shoulder_z, CURVE_POINTS + 1)[1:]]
    )
    profile = [
        (0.0, 0.0),
        (base_r - 0.004, 0.0),
        *[(radius_at(z), float(z)) for z in heights],
        (neck_r, z_top),
        (0.0, z_top),
    ]

    z0 = spout_frac * shoulder_z
    start = np.array([radius_at(z0) - wall - spout_r - 0.004, 0.0, z0])
    length = (shoulder_z - tip_drop - z0) / np.cos(np.deg2rad(tilt))
    # the handle's low end sits between two profile heights (no sliver faces where it joins)
    z_low = belly_z + 0.5 * (shoulder_z - belly_z) / CURVE_POINTS
    z_high = shoulder_z - tube_r - 0.01
    handle = loop_handle(
        max(radius_at(z_low), radius_at(z_high)),
        z_low,
        z_high,
        tube_r,
        (radius_at(z_low) - wall - 0.002, radius_at(z_high) - wall - 0.002),
        reach,
    ).rotate((0.0, 0.0, 180.0))
    kettle = vessel(
        profile,
        wall,
        SEGMENTS,
        cavity_to=shoulder_z,
        bore_radius=open_r,
        attachments=(spout(start, tilt, length, spout_r, tip_r, False), handle),
        cuts=(spout(start, tilt, length, spout_r, tip_r, True),),
    )

    lid = drop_in_lid(
        z_top,
        neck_r + overhang,
        lid_t,
        open_r - radial_offset(clearance, SEGMENTS),
        lip_wall,
        lip_depth,
        dome_h,
        knob_r,
        knob_h,
        SEGMENTS,
    )

    return Design(
        parts=[("kettle", to_trimesh(kettle)), ("lid", to_trimesh(lid))],
        fits=(band_fit("lid", "kettle", z_top - lip_depth, z_top, clearance),),
        rests=(("lid", "kettle"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``kettle`` and ``lid`` in metres, assembled (lid on the opening)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="kettle_lid", macro_category="daily", build=build)
