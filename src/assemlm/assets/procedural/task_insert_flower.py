"""``insert_flower`` (daily; real task, DESIGN 9): a curved-stem flower standing in a vase.

Paper sizes, kept exact in every instance: the flower is 45 cm tall (stem end to the highest
petal), its stem spans 20 cm horizontally (the centreline moves 20 cm in +x between its ends),
the vase is 23.2 cm tall with a 6 cm opening (the inside diameter of its lip). Assembled: the
stem's flat end rests on the vase's inside floor at the centre; the stem rises straight up
through the neck and bends towards +x in a circular arc above it, ending in a bloom (a round
head in a ring of petals, facing along the stem's end).

Unstated sizes (:class:`FlowerDims`) are jittered by up to ±5%; the straight part of the stem
then takes whatever length makes the flower exactly 45 cm tall. The vase is a solid of
revolution whose rings are 48-gons with vertices on the x and y axes (so the lip spans exactly
6 cm in x and y). Metres, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural._tasks import ellipsoid, jittered, planar_tube, revolved, union
from assemlm.assets.procedural.base import GeneratorError, Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import CIRCLE_SEGMENTS, to_trimesh

#: Flower height, stem end to top (m; paper: 45 cm).
FLOWER_HEIGHT = 0.45
#: Horizontal span of the stem centreline (m; paper: about 20 cm).
STEM_SPAN = 0.20
#: Vase height and opening (inside diameter of the lip) (m; paper: 23.2 cm and 6 cm).
VASE_HEIGHT, VASE_OPENING = 0.232, 0.06
#: Petals in the bloom's ring.
PETALS = 6
#: Smallest gap (m) between the stem and the vase's lip.
MIN_LIP_GAP = 0.01


@dataclass(frozen=True)
class FlowerDims:
    """Sizes the paper does not state (m, except ``bend_deg``)."""

    stem_radius: float = 0.003
    bend_deg: float = 80.0  # angle between the stem's start (vertical) and end tangents
    head_radius: float = 0.016
    petal_length: float = 0.026
    petal_width: float = 0.013
    petal_thickness: float = 0.004
    vase_base_radius: float = 0.04
    vase_belly_radius: float = 0.055
    vase_belly_z: float = 0.08
    vase_neck_z: float = 0.17  # where the straight neck (inside radius VASE_OPENING / 2) starts
    vase_wall: float = 0.005
    vase_floor: float = 0.01


# ----------------------------------------------------------------------------- vase
def vase_profile(dims: FlowerDims) -> list[tuple[float, float]]:
    """(radius, z) outline of the vase wall's half cross-section, counter-clockwise (m)."""
    lip = VASE_OPENING / 2
    w = dims.vase_wall
    return [
        (0.0, 0.0),
        (dims.vase_base_radius, 0.0),
        (dims.vase_belly_radius, dims.vase_belly_z),
        (lip + w, dims.vase_neck_z),
        (lip + w, VASE_HEIGHT),
        (lip, VASE_HEIGHT),
        (lip, dims.vase_neck_z),
        (dims.vase_belly_radius - w, dims.vase_belly_z),
        (dims.vase_base_radius - w, dims.vase_floor),
        (0.0, dims.vase_floor),
    ]


# ----------------------------------------------------------------------------- flower
def stem_centreline(straight: float, radius: float):
    """Centreline of a stem rising ``straight`` metres from the origin, then bending towards +x
    along a circular arc of ``radius`` (see :data:`._tasks.Centreline`)."""

    def curve(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(s, dtype=np.float64)
        angle = np.clip(s - straight, 0.0, None) / radius
        up = np.minimum(s, straight) + radius * np.sin(angle)
        points = np.stack([radius * (1.0 - np.cos(angle)), np.zeros_like(s), up], axis=1)
        return points, angle

    return curve


def bloom(dims: FlowerDims) -> Manifold:
    """Head and petal ring around +z, with the stem's end at the origin."""
    parts = [Manifold.sphere(dims.head_radius, 32).translate((0.0, 0.0, 0.4 * dims.head_radius))]
    petal = ellipsoid((dims.petal_length / 2, dims.petal_width / 2, dims.petal_thickness / 2))
    petal = petal.rotate((0.0, -30.0, 0.0)).translate(
        (dims.head_radius + 0.3 * dims.petal_length, 0.0, 0.6 * dims.head_radius)
    )
    parts += [petal.rotate((0.0, 0.0, k * 360.0 / PETALS)) for k in range(PETALS)]
    return union(parts)


def flower(dims: FlowerDims, straight: float) -> Manifold:
    """Stem (straight part ``straight`` m, then the arc spanning ``STEM_SPAN``) and bloom, with
    the stem's end at the origin."""
    bend = math.radians(dims.bend_deg)
    radius = STEM_SPAN / (1.0 - math.cos(bend))
    length = straight + radius * bend
    curve = stem_centreline(straight, radius)
    stem = planar_tube(curve, length, dims.stem_radius)
    (end,), _ = curve(np.array([length]))
    head = bloom(dims).rotate((0.0, dims.bend_deg, 0.0)).translate(tuple(end))
    return union([stem, head])


def exact_height_flower(dims: FlowerDims) -> tuple[Manifold, float]:
    """:func:`flower` with the straight part of the stem sized so the flower is exactly
    ``FLOWER_HEIGHT`` tall (lengthening the straight part raises everything above it), and
    that straight length (m)."""
    trial = flower(dims, 0.0)
    straight = FLOWER_HEIGHT - float(np.asarray(trial.bounding_box())[5])
    return flower(dims, straight), straight


def stem_reach_at(dims: FlowerDims, straight: float, height: float) -> float:
    """Largest distance (m) of the stem's surface from the vertical axis through its end, at
    ``height`` metres above the end (circular section of the tilted tube: r / cos(tilt))."""
    bend = math.radians(dims.bend_deg)
    radius = STEM_SPAN / (1.0 - math.cos(bend))
    rise = max(0.0, height - straight)
    if rise >= radius:
        raise ValueError(f"height {height} m is above the stem's arc")
    tilt = math.asin(rise / radius)
    return radius * (1.0 - math.cos(tilt)) + dims.stem_radius / math.cos(tilt)


def check_stem_in_opening(dims: FlowerDims, straight: float) -> None:
    """Raise :class:`GeneratorError` unless the stem passes the vase's lip at least
    ``MIN_LIP_GAP`` inside the opening."""
    reach = stem_reach_at(dims, straight, VASE_HEIGHT - dims.vase_floor)
    if reach > VASE_OPENING / 2 - MIN_LIP_GAP:
        raise GeneratorError(
            f"insert_flower: the stem reaches {reach:.4f} m from the axis at the "
            f"lip, opening radius {VASE_OPENING / 2} m"
        )


def build(rng: np.random.Generator | None) -> list[Part]:
    """Parts ``vase`` then ``flower`` (metres); ``rng=None``: the paper's object."""
    dims = jittered(FlowerDims(), rng)
    vase = revolved(vase_profile(dims), CIRCLE_SEGMENTS)
    stem_and_bloom, straight = exact_height_flower(dims)
    check_stem_in_opening(dims, straight)
    flower_mesh = to_trimesh(stem_and_bloom.translate((0.0, 0.0, dims.vase_floor)))
    return [("vase", vase), ("flower", flower_mesh)]


GENERATOR = ProceduralGenerator(exact_first_instance=True, name="insert_flower", macro_category="daily", build=build)
