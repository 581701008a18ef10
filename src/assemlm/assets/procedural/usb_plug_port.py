"""``usb_plug_port`` (daily): a USB-A plug pushed into the port of a charger block lying port up.

The port is a rounded block with a rectangular pocket and the receptacle's contact tongue
standing in the upper half of the pocket. The plug is an overmoulded body with a cord stub and
a thin rectangular metal shell; inside the shell its own insulator fills the lower half. The
plug body rests on the port face; the shell clears the pocket walls, and the tongue clears the
shell and the insulator, by the clearance; the shell's edge clears the pocket floor.

Dimensions (metres, drawn uniformly): shell 0.0118-0.0122 x 0.0044-0.0046 outside, walls
0.0003-0.0004, 0.011-0.013 long; plug insulator 0.0014-0.0017 thick; pocket floor
0.0005-0.0015 below the shell's edge; tongue top 0.0005-0.0010 below the face; block
0.025-0.045 x 0.015-0.030 x 0.020-0.040; plug body 0.015-0.018 x 0.0075-0.009 x 0.020-0.035;
cord radius 0.0018-0.0025; clearance 0.00022-0.00035.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._daily import (
    SMALL_SEGMENTS,
    Design,
    band_fit,
    rod,
    rounded_box,
)
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh


def design(rng: np.random.Generator) -> Design:
    """Parts ``port`` and ``plug`` (see the module docstring for the ranges)."""
    shell_w, shell_h = rng.uniform(0.0118, 0.0122), rng.uniform(0.0044, 0.0046)
    wall, shell_len = rng.uniform(0.0003, 0.0004), rng.uniform(0.011, 0.013)
    insulator = rng.uniform(0.0014, 0.0017)
    floor_gap, tongue_gap = rng.uniform(0.0005, 0.0015), rng.uniform(0.0005, 0.0010)
    block = rng.uniform([0.025, 0.015, 0.020], [0.045, 0.030, 0.040])
    body = rng.uniform([0.015, 0.0075, 0.020], [0.018, 0.009, 0.035])
    cord_r = rng.uniform(0.0018, 0.0025)
    clearance = rng.uniform(0.00022, 0.00035)

    face = block[2]
    edge = face - shell_len
    hw, hh = shell_w / 2, shell_h / 2  # shell outer half sizes (x, y)
    iw, ih = hw - wall, hh - wall  # shell inner half sizes
    port = rounded_box(block[0], block[1], 0.0, face, 0.003)
    port -= box((-hw - clearance, -hh - clearance, edge - floor_gap), (hw + clearance, hh + clearance, face + 0.01))
    tongue_y0 = -ih + insulator + clearance
    port += box(
        (-iw + clearance, tongue_y0, edge - floor_gap - 0.001), (iw - clearance, ih - clearance, face - tongue_gap)
    )

    plug = rounded_box(body[0], body[1], face, face + body[2], 0.003)
    plug += rod(cord_r, face + body[2] - 0.001, face + body[2] + 0.02, SMALL_SEGMENTS)
    shell = box((-hw, -hh, edge), (hw, hh, face + 0.001))
    shell -= box((-iw, -ih, edge - 0.001), (iw, ih, face + 0.002))
    fused = 1e-5  # the insulator overlaps the shell walls so the union is one solid
    plug += shell + box((-iw - fused, -ih - fused, edge + 0.0005), (iw + fused, -ih + insulator, face + 0.001))

    return Design(
        parts=[("port", to_trimesh(port)), ("plug", to_trimesh(plug))],
        fits=(band_fit("plug", "port", edge, face - tongue_gap, clearance),),
        rests=(("plug", "port"),),
    )


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``port`` and ``plug`` in metres, assembled (plug fully inserted)."""
    return design(rng).parts


GENERATOR = ProceduralGenerator(name="usb_plug_port", macro_category="daily", build=build)
