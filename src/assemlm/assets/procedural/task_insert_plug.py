"""``insert_plug`` (daily; real task, DESIGN 9): a charger plug fully inserted into a power strip.

Paper sizes, kept exact in every instance: the plug's two flat contacts are 0.6 x 0.1 cm in
cross-section, the strip's openings 0.8 x 0.2 cm, and the full insertion depth is 1.5 cm. So a
centred contact has 0.1 cm of slack on each side across its width and 0.05 cm across its
thickness. Assembled = fully inserted: the plug body rests on the strip's top face and its
contacts reach 1.5 cm down into the openings of the middle socket (the slots are deeper, so
the contact tips touch nothing).

Layout: the strip lies along x, its top face up; each socket is a pair of openings
``CONTACT_PITCH`` apart in x, long side along y. Unstated sizes (:class:`PlugDims`) are the
paper-like defaults for ``build(None)`` and jittered by up to ±5% otherwise. Metres, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assemlm.assets.procedural._tasks import jittered
from assemlm.assets.procedural.base import Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh

#: Contact cross-section (m): width along y, thickness along x (paper: 0.6 x 0.1 cm).
CONTACT_WIDTH, CONTACT_THICKNESS = 0.006, 0.001
#: Opening of the strip (m): length along y, width along x (paper: 0.8 x 0.2 cm).
OPENING_LENGTH, OPENING_WIDTH = 0.008, 0.002
#: Full insertion depth (m), which is also the contacts' length below the plug body (1.5 cm).
INSERTION_DEPTH = 0.015
#: Centre-to-centre distance of the two contacts and of a socket's two openings (m; 12.7 mm,
#: the usual flat two-pin spacing; not varied, the plug must fit).
CONTACT_PITCH = 0.0127
#: Sockets on the strip; the plug sits in the middle one.
SOCKETS = 3
PLUG_SOCKET = 1


@dataclass(frozen=True)
class PlugDims:
    """Sizes the paper does not state (m)."""

    strip_length: float = 0.24
    strip_width: float = 0.055
    strip_height: float = 0.035
    socket_pitch: float = 0.065  # centre-to-centre distance of neighbouring sockets, along x
    slot_depth: float = 0.02  # deeper than INSERTION_DEPTH even at -5%
    body_x: float = 0.036
    body_y: float = 0.030
    body_z: float = 0.028


def socket_centres(dims: PlugDims) -> list[float]:
    """x of each socket centre (m), sockets centred on the strip."""
    return [(k - (SOCKETS - 1) / 2) * dims.socket_pitch for k in range(SOCKETS)]


def contact_offsets() -> tuple[float, float]:
    """x offsets of the two contacts (and openings) from their socket centre (m)."""
    return -CONTACT_PITCH / 2, CONTACT_PITCH / 2


def power_strip(dims: PlugDims):
    """The strip: a box with two blind openings per socket in its top face (manifold)."""
    top = dims.strip_height
    strip = box(
        (-dims.strip_length / 2, -dims.strip_width / 2, 0.0), (dims.strip_length / 2, dims.strip_width / 2, top)
    )
    for centre in socket_centres(dims):
        for dx in contact_offsets():
            x = centre + dx
            strip -= box(
                (x - OPENING_WIDTH / 2, -OPENING_LENGTH / 2, top - dims.slot_depth),
                (x + OPENING_WIDTH / 2, OPENING_LENGTH / 2, top + 0.01),
            )
    return strip


def charger_plug(dims: PlugDims):
    """The plug, fully inserted in socket ``PLUG_SOCKET``: body on the strip's top face, two
    contacts reaching ``INSERTION_DEPTH`` below it (manifold)."""
    top = dims.strip_height
    x0 = socket_centres(dims)[PLUG_SOCKET]
    plug = box(
        (x0 - dims.body_x / 2, -dims.body_y / 2, top), (x0 + dims.body_x / 2, dims.body_y / 2, top + dims.body_z)
    )
    for dx in contact_offsets():
        x = x0 + dx
        # the contact overlaps the body by 1 mm so the union is one solid
        plug += box(
            (x - CONTACT_THICKNESS / 2, -CONTACT_WIDTH / 2, top - INSERTION_DEPTH),
            (x + CONTACT_THICKNESS / 2, CONTACT_WIDTH / 2, top + 0.001),
        )
    return plug


def build(rng: np.random.Generator | None) -> list[Part]:
    """Parts ``power_strip`` then ``charger_plug`` (metres); ``rng=None``: the paper's object."""
    dims = jittered(PlugDims(), rng)
    return [("power_strip", to_trimesh(power_strip(dims))), ("charger_plug", to_trimesh(charger_plug(dims)))]


GENERATOR = ProceduralGenerator(exact_first_instance=True, name="insert_plug", macro_category="daily", build=build)
