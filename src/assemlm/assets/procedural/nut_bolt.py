"""``nut_bolt`` (daily): a hex nut on the threaded shank of a hex-head bolt standing on its head.

The bolt's thread is approximated by stacked rings (root and crest flats, ISO-like pitch about
0.15 d and depth about 0.6 pitch) over the usual thread length ``min(L, 2d + 6 mm)``; the nut's
plain bore clears the thread crests by the clearance, so the nut floats on the thread (it can
be slid off along the axis). Head and nut are hexagonal prisms with 30 degree chamfers; the nut
is turned by a random angle.

Dimensions (metres, drawn uniformly): nominal diameter d 0.006-0.012; shank length 3 d to
max(8 d, 0.03); pitch 0.14 d-0.16 d; across flats 1.5 d + 0.001 (head and nut); head height
0.6 d-0.7 d; nut height 0.8 d; clearance 0.0003-0.0006.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    lathe,
    radial_offset,
    rod,
    thread_rings,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh

#: Segments of the shank, thread and bore (a thread crest of circumradius r and a bore of
#: circumradius r + radial_offset(c) share these vertex angles).
SHANK_SEGMENTS = 32


def chamfered_hex(across_flats: float, z0: float, z1: float, turn_deg: float) -> Manifold:
    """Hexagonal prism from ``z0`` to ``z1`` (m) with both ends chamfered at 30 degrees down
    to a circle of 0.95 x ``across_flats``, turned by ``turn_deg`` about z."""
    circumradius = across_flats / np.sqrt(3.0)
    prism = Manifold.cylinder(z1 - z0, circumradius, circumradius, circular_segments=6)
    prism = prism.rotate((0.0, 0.0, turn_deg)).translate((0.0, 0.0, z0))
    r_face, r_out = 0.475 * across_flats, circumradius * 1.05
    rise = (r_out - r_face) * np.tan(np.deg2rad(30.0))
    cone = lathe([(0.0, z0), (r_face, z0), (r_out, z0 + rise), (r_out, z1 - rise), (r_face, z1), (0.0, z1)])
    return prism ^ cone


def design(rng: np.random.Generator) -> Design:
    """Parts ``bolt`` and ``nut`` (see the module docstring for the ranges)."""
    d = rng.uniform(0.006, 0.012)
    shank = rng.uniform(3 * d, max(8 * d, 0.03))
    pitch = rng.uniform(0.14, 0.16) * d
    head_h = rng.uniform(0.6, 0.7) * d
    across = 1.5 * d + 0.001
    nut_h = 0.8 * d
    clearance = rng.uniform(0.0003, 0.0006)

    r_crest = d / 2
    r_root = r_crest - 0.6 * pitch
    z_end = head_h + shank
    thread_len = min(shank, 2 * d + 0.006)
    z_thread = z_end - thread_len
    head = chamfered_hex(across, 0.0, head_h, 0.0)
    plain = rod(r_crest, head_h - 0.0005, z_thread + 1e-4, SHANK_SEGMENTS)
    threads = thread_rings(0.0, r_root, r_crest, pitch, z_thread, z_end - pitch / 2)
    tip = lathe(
        [
            (0.0, z_end - pitch / 2 - 1e-4),
            (r_root, z_end - pitch / 2 - 1e-4),
            (r_root - 0.2 * pitch, z_end),
            (0.0, z_end),
        ],
        SHANK_SEGMENTS,
    )
    bolt = head + plain + threads.revolve(circular_segments=SHANK_SEGMENTS) + tip

    z_nut = rng.uniform(z_thread + pitch, z_end - pitch - nut_h)
    bore = rod(r_crest + radial_offset(clearance, SHANK_SEGMENTS), z_nut - 0.01, z_nut + nut_h + 0.01, SHANK_SEGMENTS)
    nut = chamfered_hex(across, z_nut, z_nut + nut_h, rng.uniform(0.0, 60.0)) - bore

    return Design(
        parts=[("bolt", to_trimesh(bolt)), ("nut", to_trimesh(nut))],
        fits=(band_fit("bolt", "nut", z_nut, z_nut + nut_h, clearance),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``bolt`` and ``nut`` in metres, assembled (nut on the thread)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="nut_bolt", macro_category="daily", build=build)
