"""Perturbation policies and the pose label (DESIGN 3.4, 3.5). numpy, float64, canonical units.

A perturbation is one rigid transform per cloud: the model sees ``X_f = P_f @ A_f.T + b_f`` and
``X_m = P_m @ A_m.T + b_m`` where ``P_f``, ``P_m`` are the assembled clouds in the canonical
frame. The label ``(R, t)`` places ``X_m`` assembled in the fixed input frame:
``X_m @ R.T + t == P_m @ A_f.T + b_f``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from assemlm.geometry.rotations import axis_angle_to_matrix, random_rotations

#: Names accepted by :func:`perturbation_for`.
POLICIES = ("so3", "local")


def _frozen_array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A read-only float64 copy of ``value``, checked to have ``shape``."""
    array = np.array(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class RigidPerturbation:
    """The rigid transforms applied to the fixed (``A_f``, ``b_f``) and moving (``A_m``,
    ``b_m``) clouds: ``X = P @ A.T + b``. ``A_*`` are ``(3, 3)`` rotations, ``b_*`` ``(3,)``.

    Arrays are stored as read-only float64 copies; equality is exact (``np.array_equal``).
    """

    A_f: np.ndarray
    b_f: np.ndarray
    A_m: np.ndarray
    b_m: np.ndarray

    def __post_init__(self) -> None:
        for f in fields(self):
            shape = (3, 3) if f.name.startswith("A") else (3,)
            object.__setattr__(self, f.name, _frozen_array(getattr(self, f.name), shape, f.name))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RigidPerturbation):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    def to_dict(self) -> dict[str, list]:
        """Plain nested lists (for Parquet/JSON rows): ``{"A_f": [[...] * 3], "b_f": [...], ...}``."""
        return {f.name: getattr(self, f.name).tolist() for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RigidPerturbation:
        """Inverse of :meth:`to_dict` (extra keys are ignored; missing ones raise ``KeyError``)."""
        return cls(**{f.name: data[f.name] for f in fields(cls)})


# ----------------------------------------------------------------------------- transforms
def apply_rigid(X: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``X @ A.T + b`` for points ``X`` ``(N, 3)``, ``A`` ``(3, 3)``, ``b`` ``(3,)``."""
    return np.asarray(X, dtype=np.float64) @ np.asarray(A).T + np.asarray(b)


def to_canonical(X: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(X - b) @ A``: the inverse of :func:`apply_rigid` when ``A`` is a rotation."""
    return (np.asarray(X, dtype=np.float64) - np.asarray(b)) @ np.asarray(A)


def pose_label(p: RigidPerturbation) -> tuple[np.ndarray, np.ndarray]:
    """The label ``R = A_f @ A_m.T`` ``(3, 3)``, ``t = b_f - R @ b_m`` ``(3,)`` (DESIGN 3.5)."""
    R = p.A_f @ p.A_m.T
    return R, p.b_f - R @ p.b_m


def rotate_inputs(
    X_f: np.ndarray, X_m: np.ndarray, R: np.ndarray, t: np.ndarray, A: np.ndarray, B: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rotate the fixed input cloud by ``A`` and the moving one by ``B`` (both ``(3, 3)``, about
    the origin) and carry the label along exactly: returns ``(X_f @ A.T, X_m @ B.T, A R B^T,
    A t)``, so the new label places the new moving cloud where ``A`` puts the old assembly.
    Clouds ``(..., N, 3)``, label ``R (..., 3, 3)``, ``t (..., 3)``; float64."""
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    X_f = np.asarray(X_f, dtype=np.float64) @ np.swapaxes(A, -1, -2)
    X_m = np.asarray(X_m, dtype=np.float64) @ np.swapaxes(B, -1, -2)
    R_new = A @ np.asarray(R, dtype=np.float64) @ np.swapaxes(B, -1, -2)
    t_new = (A @ np.asarray(t, dtype=np.float64)[..., None])[..., 0]
    return X_f, X_m, R_new, t_new


def _centroid(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"{name} must have shape (N, 3) with N > 0, got {points.shape}")
    return points.mean(axis=0)


# ----------------------------------------------------------------------------- policies
def sample_so3_perturbation(P_f: np.ndarray, P_m: np.ndarray, rng: np.random.Generator) -> RigidPerturbation:
    """The ``so3`` policy: each cloud centred on its centroid ``c`` and rotated by its own
    uniform rotation ``R``: ``A = R``, ``b = -R @ c``. Draws ``R_f`` then ``R_m`` from ``rng``."""
    c_f, c_m = _centroid(P_f, "P_f"), _centroid(P_m, "P_m")
    R_f, R_m = random_rotations(rng), random_rotations(rng)
    return RigidPerturbation(A_f=R_f, b_f=-R_f @ c_f, A_m=R_m, b_m=-R_m @ c_m)


def random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    """A ``(3,)`` direction uniform on the unit sphere (normalized standard normal)."""
    while True:
        v = rng.standard_normal(3)
        norm = np.linalg.norm(v)
        if norm > 1e-12:
            return v / norm


def sample_local_perturbation(
    P_m: np.ndarray, rng: np.random.Generator, max_rot_deg: float, max_trans: float
) -> RigidPerturbation:
    """The ``local`` policy: the fixed cloud is left as it is (``A_f = I``, ``b_f = 0``); the
    moving part is rotated by ``Q`` (angle uniform in ``[0, max_rot_deg]`` degrees, axis uniform
    on the sphere, through its centroid ``c``) and shifted horizontally (``z = 0``) by a length
    uniform in ``[0, max_trans]`` (canonical units) in a uniform direction:
    ``A_m = Q``, ``b_m = c - Q @ c + shift``.

    Draw order from ``rng``: axis, angle, shift direction, shift length.
    """
    if not 0 <= max_rot_deg <= 180:
        raise ValueError(f"max_rot_deg must be in [0, 180], got {max_rot_deg}")
    if not max_trans >= 0:
        raise ValueError(f"max_trans must be >= 0, got {max_trans}")
    c = _centroid(P_m, "P_m")
    axis = random_unit_vector(rng)
    angle = np.deg2rad(rng.uniform(0.0, max_rot_deg))
    Q = axis_angle_to_matrix(axis, angle)
    direction = rng.uniform(0.0, 2 * np.pi)
    length = rng.uniform(0.0, max_trans)
    shift = length * np.array([np.cos(direction), np.sin(direction), 0.0])
    return RigidPerturbation(A_f=np.eye(3), b_f=np.zeros(3), A_m=Q, b_m=c - Q @ c + shift)


def perturbation_for(
    policy: str,
    P_f: np.ndarray,
    P_m: np.ndarray,
    rng: np.random.Generator,
    max_rot_deg: float = 10.0,
    max_trans: float = 0.1,
) -> RigidPerturbation:
    """Draw a perturbation with the named policy (``"so3"`` or ``"local"``; the ``max_*``
    bounds are used by ``local`` only). Raises ``ValueError`` for any other name."""
    if policy == "so3":
        return sample_so3_perturbation(P_f, P_m, rng)
    if policy == "local":
        _centroid(P_f, "P_f")
        return sample_local_perturbation(P_m, rng, max_rot_deg, max_trans)
    raise ValueError(f"unknown perturbation policy {policy!r}; allowed: {', '.join(map(repr, POLICIES))}")
