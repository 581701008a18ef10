"""Joint trajectories of the Rizon 4s within its velocity limits: joint-space moves (quintic
time scaling) and straight TCP lines (IK at waypoints, each seeded by the last), sampled at
the control period. Arrays of joint angles are (N, 7) in radians, one row per period ``dt``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from assemlm.twin.rizon import VELOCITY, solve_ik

#: The quintic smoothstep's peak velocity over its mean (15/8).
QUINTIC_PEAK = 1.875


def _smoothstep(s: np.ndarray) -> np.ndarray:
    return s**3 * (10 - 15 * s + 6 * s**2)


def duration(q0, q1, speed: float) -> float:
    """Seconds a quintic move from ``q0`` to ``q1`` takes with every joint's peak velocity at
    most ``speed`` (a share of its limit)."""
    delta = np.abs(np.asarray(q1, dtype=np.float64) - np.asarray(q0, dtype=np.float64))
    return float(np.max(QUINTIC_PEAK * delta / (speed * VELOCITY)))


def joint_move(q0, q1, dt: float, speed: float = 0.5) -> np.ndarray:
    """(N, 7) from ``q0`` to ``q1`` (both included) with quintic time scaling, within
    ``speed`` of every joint's velocity limit; N >= 2."""
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    steps = max(1, int(np.ceil(duration(q0, q1, speed) / dt)))
    s = _smoothstep(np.linspace(0.0, 1.0, steps + 1))
    return q0 + s[:, None] * (q1 - q0)


def line_waypoints(
    q0, start: np.ndarray, goal: np.ndarray, step_m: float = 0.005, max_jump: float = 0.3
) -> np.ndarray | None:
    """(K, 7) joint angles along the straight TCP line from pose ``start`` to pose ``goal``
    (4, 4; orientation slerped), one waypoint every ``step_m`` at most, the first seeded by
    ``q0``; None where a waypoint has no IK solution near the last (within ``max_jump`` rad
    of it on every joint: no flip to another branch)."""
    distance = float(np.linalg.norm(goal[:3, 3] - start[:3, 3]))
    angle = Rotation.from_matrix(goal[:3, :3] @ start[:3, :3].T).magnitude()
    count = max(1, int(np.ceil(max(distance / step_m, angle / np.radians(2.0)))))
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([start[:3, :3], goal[:3, :3]])))
    q, out = np.asarray(q0, dtype=np.float64), []
    for s in np.linspace(0.0, 1.0, count + 1):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = slerp(s).as_matrix(), start[:3, 3] + s * (goal[:3, 3] - start[:3, 3])
        last, q = q, solve_ik(T, q0=q, restarts=0)
        if q is None or np.max(np.abs(q - last)) > max_jump:
            return None
        out.append(q)
    return np.stack(out)


def through(waypoints: np.ndarray, dt: float, speed: float = 0.5) -> np.ndarray:
    """(N, 7) through ``waypoints`` (K, 7), each leg linear in joint space at a constant rate
    within ``speed`` of the velocity limits, sampled every ``dt``."""
    rows = [waypoints[:1]]
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        steps = max(1, int(np.ceil(np.max(np.abs(b - a) / (speed * VELOCITY)) / dt)))
        rows.append(a + np.linspace(0.0, 1.0, steps + 1)[1:, None] * (b - a))
    return np.concatenate(rows)
