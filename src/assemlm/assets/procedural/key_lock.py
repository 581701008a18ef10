"""``key_lock`` (daily): a pin-tumbler key pushed into a lock cylinder standing face up.

The lock is a cylinder housing with a front flange and a blind keyway: a narrow slot with two
ward grooves on opposite sides. The key blade has the keyway's profile shrunk by the clearance,
five V bitting cuts on its top edge and a pointed tip; its shoulder (under the bow) rests on the
lock face. The bow is a flat disc with a key-ring hole, in the blade's plane (yz).

Dimensions (metres, drawn uniformly): housing radius 0.012-0.016, length 0.030-0.045; flange
0.002-0.004 wider, 0.002-0.003 thick; keyway 0.0022-0.0030 wide, 0.0070-0.0090 tall, grooves
0.0005-0.0008 deep; blade 0.020-0.028 long (keyway 0.001-0.003 deeper); cuts 0.0004-0.0020
deep, 0.8-1.0 x (blade length - 0.008) / 4 apart from 0.004 under the face; bow radius
0.009-0.013, 0.002-0.003 thick, on a shoulder 0.003-0.006 long and 0.0006 thicker than the
keyway's full width; clearance 0.0002-0.0004.
"""

from __future__ import annotations

import numpy as np
from manifold3d import CrossSection, JoinType, Manifold

from assemlm.assets.procedural._daily import (
    Design,
    band_fit,
    extrude_x,
    lathe,
    polygon,
    prism,
    rectangle,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh

#: Pins (bitting cuts) along the blade.
PINS = 5


def keyway_section(width: float, height: float, groove_depth: float, groove_y: tuple[float, float]) -> CrossSection:
    """The keyway in the xy-plane: a ``width`` (x) x ``height`` (y) slot centred at the
    origin with a ward groove ``groove_depth`` deep on the -x side at height ``groove_y[0]``
    and on the +x side at ``groove_y[1]`` (each groove 0.0012 tall)."""
    slot = rectangle((-width / 2, -height / 2), (width / 2, height / 2))
    g, w = 0.0006, width / 2
    left = rectangle((-w - groove_depth, groove_y[0] - g), (-w + 1e-4, groove_y[0] + g))
    right = rectangle((w - 1e-4, groove_y[1] - g), (w + groove_depth, groove_y[1] + g))
    return slot + left + right


def bitting_cuts(top_y: float, depths: np.ndarray, z_positions: np.ndarray, half_thickness: float) -> Manifold:
    """V cuts (90 degree) into the blade's top edge at ``top_y``: one per depth/height pair."""
    cutters = Manifold()
    for depth, z in zip(depths, z_positions):
        reach = depth + 0.001
        v = polygon([(top_y + 0.001, z - reach), (top_y - depth, z), (top_y + 0.001, z + reach)])
        cutters += extrude_x(v, -half_thickness - 0.001, half_thickness + 0.001)
    return cutters


def design(rng: np.random.Generator) -> Design:
    """Parts ``lock`` and ``key`` (see the module docstring for the ranges)."""
    housing_r, housing_len = rng.uniform(0.012, 0.016), rng.uniform(0.030, 0.045)
    flange_dr, flange_t = rng.uniform(0.002, 0.004), rng.uniform(0.002, 0.003)
    kw_width, kw_height = rng.uniform(0.0022, 0.0030), rng.uniform(0.0070, 0.0090)
    groove_depth = rng.uniform(0.0005, 0.0008)
    groove_y = tuple(rng.uniform(-kw_height / 2 + 0.0012, kw_height / 2 - 0.0012, size=2))
    blade_len, extra_depth = rng.uniform(0.020, 0.028), rng.uniform(0.001, 0.003)
    cut_pitch = rng.uniform(0.8, 1.0) * (blade_len - 0.008) / (PINS - 1)
    cut_depths = rng.uniform(0.0004, 0.0020, size=PINS)
    bow_r, bow_t = rng.uniform(0.009, 0.013), rng.uniform(0.002, 0.003)
    clearance = rng.uniform(0.0002, 0.0004)

    face = housing_len
    tip = face - blade_len
    keyway = keyway_section(kw_width, kw_height, groove_depth, groove_y)
    flange_r = housing_r + flange_dr
    lock = lathe(
        [
            (0.0, 0.0),
            (housing_r, 0.0),
            (housing_r, face - flange_t),
            (flange_r, face - flange_t),
            (flange_r, face),
            (0.0, face),
        ]
    )
    lock -= prism(keyway, tip - extra_depth, face + 0.01)

    blade_section = keyway.offset(-clearance, JoinType.Miter)
    blade = prism(blade_section, tip, face + 0.001)  # its root is inside the shoulder
    top_y = kw_height / 2 - clearance
    z_cuts = face - 0.004 - cut_pitch * np.arange(PINS)
    blade -= bitting_cuts(top_y, cut_depths, z_cuts, kw_width)
    point = polygon([(top_y + 0.001, tip - 0.001), (top_y + 0.001, tip + 0.003), (top_y - 0.0025, tip - 0.001)])
    blade -= extrude_x(point, -kw_width, kw_width)

    neck_len = rng.uniform(0.003, 0.006)
    # the shoulder is wider than the keyway (it stops on the face) and thicker than the blade
    shoulder_y = kw_height / 2 + 0.001
    shoulder_x = kw_width / 2 + groove_depth + 0.0003
    shoulder = extrude_x(rectangle((-shoulder_y, face), (shoulder_y, face + neck_len + 0.002)), -shoulder_x, shoulder_x)
    half_t = bow_t / 2
    bow_centre = (0.0, face + neck_len + bow_r)
    bow_disc = CrossSection.circle(bow_r, 32).translate(bow_centre)
    ring_hole = CrossSection.circle(0.0025, 16).translate((0.0, bow_centre[1] + bow_r * 0.55))
    key = blade + shoulder + extrude_x(bow_disc - ring_hole, -half_t, half_t)

    return Design(
        parts=[("lock", to_trimesh(lock)), ("key", to_trimesh(key))],
        fits=(band_fit("key", "lock", tip, face, clearance),),
        rests=(("key", "lock"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``lock`` and ``key`` in metres, assembled (key fully inserted)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="key_lock", macro_category="daily", build=build)
