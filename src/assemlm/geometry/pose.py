"""The 9D pose (DESIGN 3.6): ``[t_x, t_y, t_z, R[:, 0], R[:, 1]]``, and homogeneous matrices.

All functions are *torch or numpy* (see :func:`~assemlm.geometry.rotations.torch_or_numpy`) and
take any leading batch dims. Translations are in canonical units.
"""

from __future__ import annotations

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
