"""Screw motions of a threaded joint (DESIGN 12): a thread admits no straight path in or out;
its parts are screwed.

A rigid motion with angular velocity ``w`` and linear velocity ``v`` (at the origin) moves a
point ``x`` at ``v + w × x``. The motion slides a contact surface along itself when that
velocity is tangent to the surface at every contact point ``x`` with normal ``n``:
``n · v + (x × n) · w = 0``, one linear equation per point. The contact's sliding motions are
the null space of the matrix of rows ``[x × n, n]`` (Pottmann and Randrup, "Rotational and
helical surface approximation for reverse engineering", Computing 60, 1998). A thread's flanks
are helicoids and admit exactly one: a screw about the thread's axis whose advance per turn is
the thread's lead. A plain peg in a hole admits two (slide along the axis, turn about it), a
face on a face three, so a single isolated sliding motion with a real advance is what names a
thread. Everything here is in world metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

#: Fewest contact points from which a screw is fitted (6 unknowns, with margin).
MIN_POINTS = 30
#: Share of the motion's unit 6-vector (w, v / size) that must be rotation: a mostly
#: translating sliding motion is a straight path, which the straight approach covers.
MIN_ROTATION = 0.5


@dataclass(frozen=True)
class Screw:
    """Rotation about the unit ``axis`` through ``point`` (m), advancing ``pitch_m`` metres
    along ``axis`` per radian (positive: right-handed about ``axis``)."""

    axis: np.ndarray
    point: np.ndarray
    pitch_m: float

    @property
    def lead_m(self) -> float:
        """Advance per turn (m)."""
        return 2 * np.pi * self.pitch_m

    def turn_deg(self, distance_m: float) -> float:
        """Rotation (degrees) that advances ``distance_m`` along the axis."""
        return float(np.degrees(distance_m / self.pitch_m))

    def moved(self, position, rotation: np.ndarray, distance_m: float) -> tuple[np.ndarray, np.ndarray]:
        """A body's ``position`` (m) and ``rotation`` (3, 3) after advancing ``distance_m``
        along the axis (and turning with it)."""
        turn = Rotation.from_rotvec(self.axis * (distance_m / self.pitch_m)).as_matrix()
        moved = turn @ (np.asarray(position, dtype=np.float64) - self.point) + self.point + distance_m * self.axis
        return moved, turn @ rotation


def fit_screw(points: np.ndarray, normals: np.ndarray, isolation: float) -> Screw | None:
    """The screw that slides the contact ``points`` (n, 3) with unit ``normals`` (n, 3) along
    themselves, or None when the contact does not name one: too few points, more than one
    sliding motion (the smallest singular value of the normalised rows is not below
    ``isolation`` times the next: a peg, a face, a ball), a mostly translating one, or one
    that does not advance (a surface of revolution turns in place)."""
    if len(points) < MIN_POINTS:
        return None
    centre = points.mean(axis=0)
    size = float(np.sqrt(((points - centre) ** 2).sum(axis=1).mean()))
    if size <= 0:
        return None
    x = (points - centre) / size  # unitless, so that the singular values compare across sizes
    _, sigma, vt = np.linalg.svd(np.hstack([np.cross(x, normals), normals]), full_matrices=False)
    if sigma[-1] >= isolation * sigma[-2]:
        return None
    w, v = vt[-1, :3], vt[-1, 3:] * size  # v back in metres (about the centre)
    spin = float(np.linalg.norm(w))
    if spin < MIN_ROTATION:
        return None
    pitch = float(w @ v) / spin**2
    if abs(pitch) < 1e-12:
        return None
    return Screw(axis=w / spin, point=centre + np.cross(w, v) / spin**2, pitch_m=pitch)
