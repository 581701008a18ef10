"""``bottle_cap`` (daily): a screw cap on the neck of a hollow bottle.

The bottle is a hollow body of revolution (flat base, straight side, curved shoulder) with a
neck carrying a support ring and a thread approximated by stacked rings. The cap is a ribbed
cup whose inner top face rests on the neck's lip; its skirt clears the thread crests by the
clearance and ends above the support ring. Every face of the cap is horizontal or vertical
(a square top edge, no chamfer), so that physical verification cuts it exactly into prisms
(:mod:`assemlm.sim.prisms`): a 0.8 mm chamfer left it to CoACD, whose pieces narrowed the
clearance and jammed 4 of 30 caps (seeds 0-29) in the insertion test.

Dimensions (metres, drawn uniformly): bottle radius 0.025-0.045, height 0.15-0.30, wall
0.0015-0.003, shoulder 0.6-1.5 x (radius - neck radius) tall; neck (thread root) radius
0.011-0.015, wall 0.0015-0.0025, 0.016-0.024 above the shoulder; thread 0.0008-0.0012 deep,
pitch 0.0025-0.0035; support ring 0.0012-0.0018 beyond the crests, 0.0015 tall; cap skirt
0.0012-0.0020 thick, top 0.0015-0.0025 thick, ending 0.0010-0.0020 above the support ring;
18-30 ribs 0.0004 proud (random phase); clearance 0.0003-0.0007.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural._daily import (
    SEGMENTS,
    Design,
    band_fit,
    lathe,
    radial_offset,
    revolve,
    rod,
    thread_rings,
    vessel,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh

SUPPORT_RING_HEIGHT = 0.0015
#: How far (m) the cap's grip ribs stand proud of its skirt.
RIB_HEIGHT = 0.0004


def cap_ribs(skirt_out: float, ribs: int, phase: float, z0: float, z1: float) -> Manifold:
    """``ribs`` grip ribs 0.0004 proud of the skirt (outer radius ``skirt_out``, m), each a
    box over half its angular period sunk 0.0003 into the skirt, from ``z0`` to ``z1``; the
    first starts at angle ``phase`` (radians)."""
    period = 2 * np.pi / ribs
    half_w = 0.25 * period * skirt_out
    rib = box((skirt_out - 0.0003, -half_w, z0), (skirt_out + RIB_HEIGHT, half_w, z1))
    return sum((rib.rotate((0.0, 0.0, float(np.degrees(phase + (i + 0.5) * period)))) for i in range(ribs)), Manifold())


def bottle_profile(
    radius: float, neck_r: float, shoulder_z: float, shoulder_h: float, z_lip: float
) -> list[tuple[float, float]]:
    """Outer (r, z) half-profile: rounded base edge, straight side, quarter-ellipse shoulder
    ``shoulder_h`` tall in to the neck radius at ``shoulder_z``, straight neck to the lip at
    ``z_lip`` (m)."""
    side_top = shoulder_z - shoulder_h
    angles = np.linspace(0.0, np.pi / 2, 9)
    shoulder = [(neck_r + (radius - neck_r) * np.cos(a), side_top + shoulder_h * np.sin(a)) for a in angles]
    return [(0.0, 0.0), (radius - 0.003, 0.0), (radius, 0.003), *shoulder, (neck_r, z_lip), (0.0, z_lip)]


def design(rng: np.random.Generator) -> Design:
    """Parts ``bottle`` and ``cap`` (see the module docstring for the ranges)."""
    radius, height = rng.uniform(0.025, 0.045), rng.uniform(0.15, 0.30)
    wall, shoulder = rng.uniform(0.0015, 0.003), rng.uniform(0.6, 1.5)
    neck_r, neck_wall = rng.uniform(0.011, 0.015), rng.uniform(0.0015, 0.0025)
    neck_h = rng.uniform(0.016, 0.024)
    depth, pitch = rng.uniform(0.0008, 0.0012), rng.uniform(0.0025, 0.0035)
    ring_dr = rng.uniform(0.0012, 0.0018)
    skirt_t, top_t = rng.uniform(0.0012, 0.0020), rng.uniform(0.0015, 0.0025)
    skirt_gap = rng.uniform(0.0010, 0.0020)
    ribs = int(rng.integers(18, 31))
    clearance = rng.uniform(0.0003, 0.0007)

    z_lip = height
    shoulder_z = z_lip - neck_h
    crest = neck_r + depth
    z_ring = shoulder_z + 0.003
    z_skirt = z_ring + SUPPORT_RING_HEIGHT + skirt_gap
    thread = thread_rings(neck_r - 0.0005, neck_r, crest, pitch, z_skirt + 0.001, z_lip - 0.0015)
    support = rod(crest + ring_dr, z_ring, z_ring + SUPPORT_RING_HEIGHT)
    support -= rod(neck_r - 0.0005, z_ring - 0.001, z_ring + SUPPORT_RING_HEIGHT + 0.001)
    profile = bottle_profile(radius, neck_r, shoulder_z, shoulder * (radius - neck_r), z_lip)
    bottle = vessel(
        profile,
        wall,
        cavity_from=0.0,
        cavity_to=shoulder_z,
        bore_radius=neck_r - neck_wall,
        attachments=(revolve(thread), support),
    )

    skirt_in = crest + radial_offset(clearance, SEGMENTS)
    skirt_out = skirt_in + skirt_t
    z_top = z_lip + top_t
    shell = lathe(
        [
            (skirt_in, z_skirt),
            (skirt_out, z_skirt),
            (skirt_out, z_top),
            (0.0, z_top),
            (0.0, z_lip),
            (skirt_in, z_lip),
        ]
    )
    ribs_solid = cap_ribs(skirt_out, ribs, rng.uniform(0.0, 2 * np.pi / ribs), z_skirt + 0.0003, z_top - 0.0012)
    cap = shell + ribs_solid

    return Design(
        parts=[("bottle", to_trimesh(bottle)), ("cap", to_trimesh(cap))],
        fits=(band_fit("bottle", "cap", z_skirt, z_lip, clearance),),
        rests=(("cap", "bottle"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``bottle`` and ``cap`` in metres, assembled (cap screwed down onto the lip)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="bottle_cap", macro_category="daily", build=build)
