"""Private helpers for the furniture generators: named box/cylinder parts, leg grids with
rails between the legs, carcass panels, drawers and knobs.

Every part is one watertight solid (manifold3d). Parts meet face to face: a rail ends exactly
at a leg face, a shelf exactly at a side panel, and the coordinates of the shared face come
from the same float expression on both sides, so touching parts share a plane and overlap by
zero volume. Lengths are in metres; z is up, front is -y, left is -x.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural.base import Part
from assemlm.assets.procedural.shapes import box, to_trimesh, z_cylinder

#: Segments of round legs, columns and round tops (enough for a smooth silhouette).
ROUND_SEGMENTS = 48
#: Segments of small knobs.
KNOB_SEGMENTS = 24
#: Names of leg columns (left to right) for two and three columns.
COLUMN_NAMES = {2: ("left", "right"), 3: ("left", "middle", "right")}
#: Names of leg rows (front, back).
ROW_NAMES = ("front", "back")


# ----------------------------------------------------------------------------- parts
def box_part(name: str, lo: Sequence[float], hi: Sequence[float]) -> Part:
    """An axis-aligned box part with corners ``lo`` and ``hi`` (metres)."""
    return name, to_trimesh(box(lo, hi))


def z_cylinder_part(
    name: str,
    centre_xy: Sequence[float],
    radius: float,
    z_lo: float,
    z_hi: float,
    segments: int = ROUND_SEGMENTS,
) -> Part:
    """A vertical cylinder part of ``radius`` (m) from ``z_lo`` to ``z_hi`` (m)."""
    base = (float(centre_xy[0]), float(centre_xy[1]), z_lo)
    return name, to_trimesh(z_cylinder(radius, z_hi - z_lo, base, segments))


def solid_part(name: str, solid: Manifold) -> Part:
    """Any manifold solid as a named part."""
    return name, to_trimesh(solid)


def knob(name: str, x: float, y_face: float, z: float, radius: float, length: float) -> Part:
    """A round knob sticking out of a front face at ``y = y_face`` towards -y (metres): a
    cylinder along y whose back face lies exactly on the front face."""
    solid = Manifold.cylinder(length, radius, radius, KNOB_SEGMENTS).rotate((90.0, 0.0, 0.0))
    return name, to_trimesh(solid.translate((x, y_face, z)))


def tray(lo: Sequence[float], hi: Sequence[float], wall: float, bottom: float) -> Manifold:
    """An open-top box (a drawer) filling ``lo`` .. ``hi`` (m): walls ``wall`` thick, floor
    ``bottom`` thick. Watertight, one body."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    inner_lo = lo + np.array([wall, wall, bottom])
    inner_hi = np.array([hi[0] - wall, hi[1] - wall, hi[2] + 1.0])  # open at the top
    return box(lo, hi) - box(inner_lo, inner_hi)


def open_front_box(lo: Sequence[float], hi: Sequence[float], wall: float) -> Manifold:
    """A carcass filling ``lo`` .. ``hi`` (m) with walls ``wall`` thick on every side but the
    front (-y), which is open. Watertight, one body; the cavity is returned by
    :func:`open_front_cavity`."""
    cavity_lo, cavity_hi = open_front_cavity(lo, hi, wall)
    cutter_lo = (cavity_lo[0], cavity_lo[1] - 1.0, cavity_lo[2])  # through the front face
    return box(lo, hi) - box(cutter_lo, cavity_hi)


def open_front_cavity(
    lo: Sequence[float], hi: Sequence[float], wall: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The inner box (lo, hi) of :func:`open_front_box`: its front at the carcass front."""
    return (
        (lo[0] + wall, lo[1], lo[2] + wall),
        (hi[0] - wall, hi[1] - wall, hi[2] - wall),
    )


# ----------------------------------------------------------------------------- sampling
def spread(rng: np.random.Generator, lo: float, hi: float, count: int, jitter: float) -> list[float]:
    """``count`` increasing positions from ``lo`` to ``hi`` (both ends included when
    ``count`` >= 2), evenly spaced, inner ones moved by up to ``jitter`` of the spacing."""
    if count == 1:
        return [lo]
    positions = np.linspace(lo, hi, count)
    step = (hi - lo) / (count - 1)
    positions[1:-1] += rng.uniform(-jitter, jitter, size=count - 2) * step
    return [float(p) for p in positions]


def stack(rng: np.random.Generator, z_lo: float, z_hi: float, count: int, gap: float) -> list[tuple[float, float]]:
    """``count`` z ranges filling ``z_lo`` .. ``z_hi`` (m) from the bottom, each separated
    from the next by ``gap`` (m); heights vary by up to +-15 %. The first starts at
    ``z_lo``; the last ends at ``z_hi - gap``."""
    weights = rng.uniform(0.85, 1.15, size=count)
    usable = z_hi - z_lo - count * gap
    heights = usable * weights / weights.sum()
    ranges, z = [], z_lo
    for height in heights:
        ranges.append((float(z), float(z + height)))
        z = z + height + gap
    return ranges


# ----------------------------------------------------------------------------- leg grids
@dataclass(frozen=True)
class LegGrid:
    """Square (or round) legs standing on the floor, at column centres ``xs`` (left to right;
    2 or 3) and row centres ``ys`` (front, back), each ``leg`` metres across, ``height``
    metres tall. Rails between the legs end exactly at the legs' faces."""

    xs: tuple[float, ...]
    ys: tuple[float, float]
    leg: float
    height: float

    @classmethod
    def under(cls, half_width: float, half_depth: float, leg: float, height: float, columns: int = 2) -> LegGrid:
        """Legs whose outer faces lie on the rectangle ``|x| <= half_width``,
        ``|y| <= half_depth`` (m); ``columns`` 2 or 3 (a middle pair)."""
        outer = half_width - leg / 2
        xs = (-outer, outer) if columns == 2 else (-outer, 0.0, outer)
        inner = half_depth - leg / 2
        return cls(xs=xs, ys=(-inner, inner), leg=leg, height=height)

    @property
    def columns(self) -> tuple[str, ...]:
        return COLUMN_NAMES[len(self.xs)]

    def leg_name(self, row: int, column: int) -> str:
        return f"leg_{ROW_NAMES[row]}_{self.columns[column]}"

    def legs(self, round_legs: bool = False) -> list[Part]:
        """The legs, front row then back row, left to right: square boxes or cylinders of
        diameter ``leg`` (the cylinder's top is inside the square's footprint)."""
        parts = []
        half = self.leg / 2
        for row, y in enumerate(self.ys):
            for column, x in enumerate(self.xs):
                name = self.leg_name(row, column)
                if round_legs:
                    parts.append(z_cylinder_part(name, (x, y), half, 0.0, self.height))
                else:
                    parts.append(box_part(name, (x - half, y - half, 0.0), (x + half, y + half, self.height)))
        return parts

    def _inset_range(self, centre: float, side: int, thickness: float, inset: float) -> tuple[float, float]:
        """The range of a rail ``thickness`` wide inside a leg centred at ``centre``:
        ``inset`` (m) in from the leg's outer face on ``side`` (-1 or +1; 0 centres it)."""
        if side == 0:
            return centre - thickness / 2, centre + thickness / 2
        outer = centre + side * self.leg / 2
        near = outer - side * inset
        far = near - side * thickness
        return min(near, far), max(near, far)

    def _column_side(self, column: int) -> int:
        if column == 0:
            return -1
        return 1 if column == len(self.xs) - 1 else 0

    def long_rails(
        self, prefix: str, z_lo: float, z_hi: float, thickness: float, inset: float = 0.0, rows: Sequence[int] = (0, 1)
    ) -> list[Part]:
        """Rails along x between neighbouring legs of each row in ``rows`` (0 front, 1 back):
        ``prefix_front`` (or ``prefix_front_left`` / ``_right`` with three columns),
        ``thickness`` (m) deep, ``inset`` (m) in from the legs' outer faces, z ``z_lo`` ..
        ``z_hi`` (m)."""
        half = self.leg / 2
        parts = []
        for row in rows:
            y_lo, y_hi = self._inset_range(self.ys[row], -1 if row == 0 else 1, thickness, inset)
            for column in range(len(self.xs) - 1):
                name = f"{prefix}_{ROW_NAMES[row]}"
                if len(self.xs) > 2:
                    name += f"_{COLUMN_NAMES[2][column]}"
                x_lo, x_hi = self.xs[column] + half, self.xs[column + 1] - half
                parts.append(box_part(name, (x_lo, y_lo, z_lo), (x_hi, y_hi, z_hi)))
        return parts

    def cross_rails(
        self,
        prefix: str,
        z_lo: float,
        z_hi: float,
        thickness: float,
        inset: float = 0.0,
        columns: Sequence[int] | None = None,
    ) -> list[Part]:
        """Rails along y between the front and back leg of each column in ``columns`` (all by
        default): ``prefix_left`` / ``_middle`` / ``_right``, ``thickness`` (m) wide, outer
        ones ``inset`` (m) in from the legs' outer faces, z ``z_lo`` .. ``z_hi`` (m)."""
        half = self.leg / 2
        columns = range(len(self.xs)) if columns is None else columns
        y_lo, y_hi = self.ys[0] + half, self.ys[1] - half
        parts = []
        for column in columns:
            x_lo, x_hi = self._inset_range(self.xs[column], self._column_side(column), thickness, inset)
            parts.append(box_part(f"{prefix}_{self.columns[column]}", (x_lo, y_lo, z_lo), (x_hi, y_hi, z_hi)))
        return parts

    def inner_x(self, column: int) -> float:
        """The x of the inner face (towards the middle) of an outer column's legs."""
        return self.xs[column] - self._column_side(column) * self.leg / 2

    def outer_y(self, row: int) -> float:
        """The y of the outer face of a row's legs (front face for row 0, back for row 1)."""
        return self.ys[row] + (-1 if row == 0 else 1) * self.leg / 2
