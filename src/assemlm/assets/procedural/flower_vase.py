"""``flower_vase`` (daily): a flower whose stem passes through the narrow neck of a bud vase.

The vase is a hollow body of revolution (flat base, bulging body, shoulder narrowing to a
thick-walled neck with a flared lip) whose neck bore clears the stem by the clearance. The
flower is a straight stem standing on the vase's inner floor with a bloom (a tulip-like solid
of revolution) on top.

Dimensions (metres, drawn uniformly): vase height 0.12-0.25 (shoulder), body radius
0.030-0.060 at 0.30-0.50 of the height, base radius 0.60-0.90 of the body, wall 0.002-0.004;
neck 0.020-0.050 high, neck wall 0.003-0.006, lip 0.001-0.003 proud; stem radius
0.0015-0.0030, 0.06-0.20 above the lip; bloom radius 0.015-0.035, height 0.020-0.045;
clearance 0.0003-0.0008.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._daily import (
    SEGMENTS,
    Design,
    band_fit,
    lathe,
    radial_offset,
    vessel,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh

#: Points on the vase's curved body profile.
BODY_POINTS = 12


def vase_profile(
    base_r: float, body_r: float, body_z: float, neck_r: float, shoulder_z: float, z_top: float, lip: float
) -> list[tuple[float, float]]:
    """Outer (r, z) half-profile: a sine swell from the base to the body's widest point at
    ``body_z``, a cosine fall to the neck radius at ``shoulder_z``, a straight neck flaring by
    ``lip`` over its last 0.004 (m)."""
    z = np.linspace(0.003, shoulder_z, BODY_POINTS)
    up = base_r + (body_r - base_r) * np.sin(np.pi / 2 * np.clip(z / body_z, 0, 1))
    down = neck_r + (body_r - neck_r) * np.cos(np.pi / 2 * np.clip((z - body_z) / (shoulder_z - body_z), 0, 1))
    body = [(float(r), float(h)) for r, h in zip(np.where(z <= body_z, up, down), z)]
    return [(0.0, 0.0), (base_r - 0.003, 0.0), *body, (neck_r, z_top - 0.004), (neck_r + lip, z_top), (0.0, z_top)]


def flower(
    stem_r: float, z_floor: float, z_stem_top: float, bloom_r: float, bloom_h: float
) -> list[tuple[float, float]]:
    """(r, z) half-profile of a stem from ``z_floor`` up to ``z_stem_top`` and a bloom above
    it: a cup widening to ``bloom_r`` with a domed centre, ``bloom_h`` tall (m)."""
    z_b = z_stem_top
    return [
        (0.0, z_floor),
        (stem_r, z_floor),
        (stem_r, z_b),
        (0.35 * bloom_r, z_b + 0.2 * bloom_h),
        (0.85 * bloom_r, z_b + 0.55 * bloom_h),
        (bloom_r, z_b + bloom_h),
        (0.7 * bloom_r, z_b + 0.8 * bloom_h),
        (0.3 * bloom_r, z_b + 0.85 * bloom_h),
        (0.0, z_b + 0.95 * bloom_h),
    ]


def design(rng: np.random.Generator) -> Design:
    """Parts ``vase`` and ``flower`` (see the module docstring for the ranges)."""
    shoulder_z, body_frac = rng.uniform(0.12, 0.25), rng.uniform(0.30, 0.50)
    body_r = rng.uniform(0.030, 0.060)
    base_r, wall = rng.uniform(0.60, 0.90) * body_r, rng.uniform(0.002, 0.004)
    neck_h, neck_wall, lip = (rng.uniform(0.020, 0.050), rng.uniform(0.003, 0.006), rng.uniform(0.001, 0.003))
    stem_r, stem_out = rng.uniform(0.0015, 0.0030), rng.uniform(0.06, 0.20)
    bloom_r, bloom_h = rng.uniform(0.015, 0.035), rng.uniform(0.020, 0.045)
    clearance = rng.uniform(0.0003, 0.0008)

    bore_r = stem_r + radial_offset(clearance, SEGMENTS)
    neck_r = bore_r + neck_wall
    z_top = shoulder_z + neck_h
    profile = vase_profile(base_r, body_r, body_frac * shoulder_z, neck_r, shoulder_z, z_top, lip)
    vase = vessel(profile, wall, SEGMENTS, cavity_to=shoulder_z, bore_radius=bore_r)
    stem_and_bloom = lathe(flower(stem_r, wall, z_top + stem_out, bloom_r, bloom_h), SEGMENTS)

    return Design(
        parts=[("vase", to_trimesh(vase)), ("flower", to_trimesh(stem_and_bloom))],
        fits=(band_fit("flower", "vase", shoulder_z, z_top, clearance),),
        rests=(("flower", "vase"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``vase`` and ``flower`` in metres, assembled (stem through the neck, standing on
    the vase's floor)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="flower_vase", macro_category="daily", build=build)
