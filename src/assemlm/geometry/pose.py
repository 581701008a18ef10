"""The 9D pose (DESIGN 3.6): ``[t_x, t_y, t_z, R[:, 0], R[:, 1]]``, and homogeneous matrices.

All functions are *torch or numpy* (see :func:`~assemlm.geometry.rotations.torch_or_numpy`) and
take any leading batch dims. Translations are in canonical units.
"""

from __future__ import annotations

import numpy as np
import torch

from assemlm.geometry.rotations import gram_schmidt, torch_or_numpy

#: Length of the pose vector.
POSE_DIM = 9


def _broadcast_rt(R: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Check ``R`` ``(..., 3, 3)`` and ``t`` ``(..., 3)`` and broadcast their leading dims."""
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {tuple(R.shape)}")
    if t.shape[-1:] != (3,):
        raise ValueError(f"t must have shape (..., 3), got {tuple(t.shape)}")
    lead = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    return R.expand(*lead, 3, 3), t.expand(*lead, 3)


@torch_or_numpy
def pose9_from_rt(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``R`` ``(..., 3, 3)``, ``t`` ``(..., 3)`` -> ``(..., 9)``: translation, then the first and
    second COLUMNS of ``R``."""
    R, t = _broadcast_rt(R, t)
    return torch.cat([t, R[..., :, 0], R[..., :, 1]], dim=-1)


@torch_or_numpy
def rt_from_pose9(p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(..., 9)`` -> ``(R (..., 3, 3), t (..., 3))``; ``R`` by Gram-Schmidt on entries 3:6 and
    6:9, so any (non-degenerate) 9-vector, e.g. a quantized or predicted one, gives a rotation."""
    if p.shape[-1:] != (POSE_DIM,):
        raise ValueError(f"pose must have shape (..., 9), got {tuple(p.shape)}")
    return gram_schmidt(p[..., 3:6], p[..., 6:9]), p[..., 0:3]


@torch_or_numpy
def to_homogeneous(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``R`` ``(..., 3, 3)``, ``t`` ``(..., 3)`` -> ``(..., 4, 4)`` ``[[R, t], [0, 0, 0, 1]]``
    (acts on column vectors: ``x' = R x + t``)."""
    R, t = _broadcast_rt(R, t)
    top = torch.cat([R, t[..., :, None]], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)


def transform_from_pose9(pose9: np.ndarray) -> np.ndarray:
    """One ``(9,)`` pose -> its ``(4, 4)`` transform ``[[R, t], [0, 0, 0, 1]]`` (numpy), R by
    Gram-Schmidt. A degenerate pose (first column zero, or the two columns parallel, e.g. an
    answer repeating one bin) would give a matrix that is no rotation: there the first
    column falls back to x (when zero) and the second to the unit axis least aligned with
    the first, so R is always a rotation, with R[:, 0] along the pose's first column
    whenever that is non-zero."""
    pose9 = np.asarray(pose9, dtype=np.float64)
    R, t = rt_from_pose9(pose9)
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
        c1 = pose9[3:6] if np.linalg.norm(pose9[3:6]) > 1e-9 else np.eye(3)[0]
        c2 = np.eye(3)[np.argmin(np.abs(c1))]
        R, t = rt_from_pose9(np.concatenate([t, c1, c2]))
    return to_homogeneous(R, t)


def rotations_from_pose9(pose9: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(B, 9)`` poses -> ``(R (B, 3, 3), t (B, 3))`` (numpy), each through
    :func:`transform_from_pose9`: always rotations, also for degenerate poses (what the
    prediction API reports is what the metrics score)."""
    transforms = np.stack([transform_from_pose9(p) for p in np.asarray(pose9)]) if len(pose9) else np.zeros((0, 4, 4))
    return transforms[:, :3, :3], transforms[:, :3, 3]
