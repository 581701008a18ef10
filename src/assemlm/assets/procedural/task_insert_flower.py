"""``insert_flower`` (daily; real task, DESIGN 9): a curved-stem flower standing in a vase.

Paper sizes, kept exact in every instance: the flower is 45 cm tall (stem end to the highest
petal), its stem spans 20 cm horizontally (the centreline moves 20 cm in +x between its ends),
the vase is 23.2 cm tall with a 6 cm opening (the inside diameter of its lip). Upright, the
stem's flat end stands on the vase's inside floor at the centre, the stem rises straight up
through the neck and bends towards +x in a circular arc above it, ending in a bloom (a round
head in a ring of petals, facing along the stem's end). Its centre of mass is far out on +x,
so it cannot stand so: assembled, the flower is at its rest pose (:func:`leaning_rest`),
tipped towards +x, its foot in the corner of the inside floor and wall at -x, the stem
against the lip at +x.

Unstated sizes (:class:`FlowerDims`) are jittered by up to ±5%; the straight part of the stem
then takes whatever length makes the flower exactly 45 cm tall. The vase is a solid of
revolution whose rings are 48-gons with vertices on the x and y axes (so the lip spans exactly
6 cm in x and y). Metres, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from manifold3d import Manifold
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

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
#: Smallest gap (m) between the upright stem and the vase's lip.
MIN_LIP_GAP = 0.01
#: The rest pose's lean is solved to this (degrees).
LEAN_TOL_DEG = 1e-6
#: The stem's foot: its surface this far (m) above its lowest point.
FOOT_M = 0.01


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


def vase_inner_radius(dims: FlowerDims, z) -> np.ndarray:
    """The vase's inside radius (m) at heights ``z`` (m), from its profile; below the floor the
    floor's rim radius, above the lip the lip's."""
    inner = vase_profile(dims)[5:-1][::-1]  # floor rim up to the lip, z increasing
    return np.interp(z, [p[1] for p in inner], [p[0] for p in inner])


def inside_vase(dims: FlowerDims, point) -> bool:
    """Whether ``point`` (3,) m, in the upright vase's frame, is in its hollow: below the lip
    and within the inside radius at its height. No floor bound: below the inside floor within
    its rim is the vase's own solid base, reached only by sinking into it from the hollow."""
    x, y, z = (float(v) for v in point)
    return z < VASE_HEIGHT and math.hypot(x, y) < float(vase_inner_radius(dims, z))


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


def leaned(angle_deg: float, shift) -> np.ndarray:
    """(4, 4) a rotation by ``angle_deg`` about +y (a positive angle tips +z towards +x), then
    the translation ``shift`` (3,) m."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", angle_deg, degrees=True).as_matrix()
    T[:3, 3] = shift
    return T


def lip_reach(mesh: trimesh.Trimesh) -> float:
    """Largest x (m) of ``mesh``'s section at the lip's height."""
    section = mesh.section(plane_origin=(0.0, 0.0, VASE_HEIGHT), plane_normal=(0.0, 0.0, 1.0))
    return float(section.vertices[:, 0].max())


def in_the_corner(dims: FlowerDims, upright: trimesh.Trimesh, angle_deg: float) -> np.ndarray:
    """(4, 4) ``upright`` (the flower standing on the inside floor) tipped by ``angle_deg``
    towards +x and moved down onto the floor and along -x until its foot meets the inside wall.
    The wall is met in the plane y = 0, where the vase's rings and the stem's sections have
    vertices (exact there; the foot's other vertices stay clear of the rings' chords, which
    stand closer to the axis: the tests check that nothing overlaps)."""
    points = upright.vertices @ leaned(angle_deg, np.zeros(3))[:3, :3].T
    drop = dims.vase_floor - float(points[:, 2].min())
    foot = points[(np.abs(points[:, 1]) < 1e-9) & (points[:, 2] + drop <= dims.vase_floor + FOOT_M)]
    gaps = foot[:, 0] + vase_inner_radius(dims, foot[:, 2] + drop)
    return leaned(angle_deg, (-float(gaps.min()), 0.0, drop))


def leaning_rest(dims: FlowerDims, upright: trimesh.Trimesh) -> np.ndarray:
    """(4, 4) the flower's rest pose from ``upright``: its centre of mass is far out on +x, so
    it tips that way; its foot slides on the inside floor into the corner with the wall at -x
    and the stem comes to lie against the lip's inner edge at +x (the lean solved on the mesh
    to :data:`LEAN_TOL_DEG`). Floor, wall and lip then hold it without friction."""

    def gap(angle_deg: float) -> float:
        return VASE_OPENING / 2 - lip_reach(upright.copy().apply_transform(in_the_corner(dims, upright, angle_deg)))

    if gap(0.0) <= 0 or gap(30.0) >= 0:
        raise GeneratorError("insert_flower: no lean between 0 and 30 degrees puts the stem on the lip")
    return in_the_corner(dims, upright, brentq(gap, 0.0, 30.0, xtol=LEAN_TOL_DEG))


def upright_flower(dims: FlowerDims) -> trimesh.Trimesh:
    """The flower (m) standing upright on the vase's inside floor at its centre."""
    stem_and_bloom, straight = exact_height_flower(dims)
    check_stem_in_opening(dims, straight)
    return to_trimesh(stem_and_bloom.translate((0.0, 0.0, dims.vase_floor)))


def assembled(dims: FlowerDims) -> tuple[list[Part], np.ndarray]:
    """Parts ``vase`` then ``flower`` at its rest pose (metres), and that rest pose (4, 4) of
    :func:`upright_flower`."""
    upright = upright_flower(dims)
    rest = leaning_rest(dims, upright)
    return [("vase", revolved(vase_profile(dims), CIRCLE_SEGMENTS)), ("flower", upright.apply_transform(rest))], rest


def build(rng: np.random.Generator | None) -> list[Part]:
    """:func:`assembled`'s parts; ``rng=None``: the paper's object."""
    return assembled(jittered(FlowerDims(), rng))[0]


GENERATOR = ProceduralGenerator(exact_first_instance=True, name="insert_flower", macro_category="daily", build=build)
