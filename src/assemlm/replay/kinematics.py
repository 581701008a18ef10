"""Which joint-7 generation a recording's robot has (DESIGN 8): the forward kinematics of the
logged joint angles against the logged flange pose, for both generations
(:data:`assemlm.twin.rizon.JOINT7_XYZ`, about 4 cm apart at the flange).

With the driver's robot states (q and the flange pose in one message) the flange positions are
compared directly. With joint states and TCP poses only, each joint state is paired with the
TCP pose of the nearest time (within :data:`PAIR_NS`) and the TCP's constant offset from the
flange (the mounted tool, which the URDF does not know) is fitted per generation as the mean of
``flange^-1 @ tcp``; the residual is what the fit leaves. A generation fits when its largest
residual is under ``logs.fk_tolerance_m``; none fitting is a mismatch. The older joint 7 sits
4 cm further along its own axis and 3 mm across it: a fitted tool offset absorbs the 4 cm, so
from TCP poses only the 3 mm (turning with joint 7) tell the generations apart, and where both
fit the check says it is ambiguous; the flange pose of the robot states tells them apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assemlm.twin.rizon import JOINT7_XYZ, flange_pose

#: A joint state and a TCP pose pair up when logged this close in time (ns).
PAIR_NS = 5_000_000
#: Samples used, evenly through the episode.
MAX_SAMPLES = 12


@dataclass(frozen=True)
class KinematicsCheck:
    source: str  # "robot_states" (flange logged) or "tcp_pose" (tool offset fitted)
    samples: int
    residual_m: dict[str, float]  # generation -> largest position residual (m)
    generation: str | None  # the best fitting one, None when none fits
    tolerance_m: float

    @property
    def mismatch(self) -> bool:
        return self.generation is None

    @property
    def ambiguous(self) -> bool:
        return sum(r <= self.tolerance_m for r in self.residual_m.values()) > 1

    def to_json(self) -> dict:
        return {
            "source": self.source,
            "samples": self.samples,
            "residual_m": self.residual_m,
            "generation": self.generation,
            "mismatch": self.mismatch,
            "ambiguous": self.ambiguous,
            "tolerance_m": self.tolerance_m,
        }


def _evenly(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, MAX_SAMPLES)).round().astype(int))


def flange_residual(q: np.ndarray, flange: np.ndarray, generation: str) -> float:
    """Largest distance (m) between the FK flange positions of ``q`` (N, 7) and ``flange`` (N, 3)."""
    fk = np.stack([flange_pose(angles, generation)[:3, 3] for angles in q])
    return float(np.linalg.norm(fk - flange, axis=1).max())


def tool_residual(q: np.ndarray, tcp: np.ndarray, generation: str) -> float:
    """Largest distance (m) between ``tcp`` (N, 4, 4) positions and the FK flanges of ``q``
    (N, 7) carrying the best constant tool offset."""
    flanges = np.stack([flange_pose(angles, generation) for angles in q])
    offsets = np.einsum("nji,nj->ni", flanges[:, :3, :3], tcp[:, :3, 3] - flanges[:, :3, 3])  # in flange frames
    offset = offsets.mean(axis=0)
    predicted = np.einsum("nij,j->ni", flanges[:, :3, :3], offset) + flanges[:, :3, 3]
    return float(np.linalg.norm(predicted - tcp[:, :3, 3], axis=1).max())


def pair_by_time(stamps_a: np.ndarray, stamps_b: np.ndarray, within_ns: int = PAIR_NS) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i, j)`` pairing each time of ``stamps_a`` with the nearest of sorted ``stamps_b``
    when within ``within_ns``."""
    if not len(stamps_a) or not len(stamps_b):
        return np.zeros(0, int), np.zeros(0, int)
    right = (
        np.clip(np.searchsorted(stamps_b, stamps_a), 1, len(stamps_b) - 1)
        if len(stamps_b) > 1
        else np.zeros(len(stamps_a), int)
    )
    left = np.maximum(right - 1, 0)
    nearest = np.where(np.abs(stamps_b[left] - stamps_a) <= np.abs(stamps_b[right] - stamps_a), left, right)
    keep = np.abs(stamps_b[nearest] - stamps_a) <= within_ns
    return np.flatnonzero(keep), nearest[keep]


def check_generation(q: np.ndarray, poses: np.ndarray, source: str, tolerance_m: float) -> KinematicsCheck | None:
    """The check for joint angles ``q`` (N, 7) and their flange (``source`` ``robot_states``) or
    TCP (``tcp_pose``) poses (N, 4, 4); None without samples."""
    if not len(q):
        return None
    keep = _evenly(len(q))
    q, poses = q[keep], poses[keep]
    if source == "robot_states":
        residual = {g: flange_residual(q, poses[:, :3, 3], g) for g in JOINT7_XYZ}
    else:
        residual = {g: tool_residual(q, poses, g) for g in JOINT7_XYZ}
    best = min(residual, key=residual.get)
    return KinematicsCheck(source, len(q), residual, best if residual[best] <= tolerance_m else None, tolerance_m)
