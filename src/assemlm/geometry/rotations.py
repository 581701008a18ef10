"""Rotations in SO(3): uniform sampling, axis-angle, Gram-Schmidt from two columns, Kabsch
alignment of matched vectors, geodesic angle.

Conventions (DESIGN 3): rows are points, ``X @ R.T`` rotates a cloud; angles are in radians.
Functions marked *torch or numpy* take either kind of array and return the kind they were given
(the math is written once, in torch; numpy inputs go through :func:`torch_or_numpy`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import torch

F = TypeVar("F", bound=Callable[..., Any])

#: Norms below this are treated as zero by :func:`gram_schmidt` (avoids 0 / 0).
NORM_EPS = 1e-12


# ----------------------------------------------------------------------------- torch or numpy
def _to_torch(value: Any) -> Any:
    """A numpy array as a tensor (floats keep their dtype, other dtypes become float64).

    Shares memory when it can; read-only or negatively strided arrays are copied (torch does
    not take them)."""
    if not isinstance(value, np.ndarray):
        return value
    if not np.issubdtype(value.dtype, np.floating):
        value = value.astype(np.float64)
    value = np.ascontiguousarray(value)
    if not value.flags.writeable:
        value = value.copy()
    return torch.from_numpy(value)


def _to_numpy(value: Any) -> Any:
    """Tensors (also inside tuples) back to numpy; a 0-d result becomes a numpy scalar."""
    if isinstance(value, tuple):
        return tuple(_to_numpy(v) for v in value)
    if isinstance(value, torch.Tensor):
        array = value.detach().cpu().numpy()
        return array[()] if array.ndim == 0 else array
    return value


def torch_or_numpy(fn: F) -> F:
    """Decorate a function written in torch so that it also takes numpy arrays.

    If no positional or keyword argument is a ``torch.Tensor``, numpy arguments are converted
    with ``torch.from_numpy`` (float64 stays float64), ``fn`` runs, and tensor results come
    back as numpy arrays. With any tensor argument, numpy arguments are converted and the
    result stays torch (mixing dtypes follows torch's rules, so keep them equal).
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        values = [*args, *kwargs.values()]
        if any(isinstance(v, torch.Tensor) for v in values):
            return fn(*[_to_torch(a) for a in args], **{k: _to_torch(v) for k, v in kwargs.items()})
        if not any(isinstance(v, np.ndarray) for v in values):
            return fn(*args, **kwargs)
        out = fn(*[_to_torch(a) for a in args], **{k: _to_torch(v) for k, v in kwargs.items()})
        return _to_numpy(out)

    return wrapper  # type: ignore[return-value]


# ----------------------------------------------------------------------------- sampling
def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` as ``(w, x, y, z)`` -> rotation matrices ``(..., 3, 3)``.

    ``q`` is normalized first, so any non-zero quaternion is accepted.
    """
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def random_rotations(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Rotations drawn uniformly (Haar measure) on SO(3), float64.

    Returns ``(3, 3)`` when ``n`` is None, else ``(n, 3, 3)``; det is +1. A normalized standard
    normal 4-vector is uniform on the unit quaternion sphere, which covers SO(3) uniformly.
    Draws exactly ``4`` (or ``4 n``) standard normals from ``rng``.
    """
    if n is not None and n < 0:
        raise ValueError(f"n must be >= 0 or None, got {n}")
    shape = (4,) if n is None else (n, 4)
    q = rng.standard_normal(shape)
    # A draw of norm exactly zero has probability zero; guard it anyway.
    q[np.linalg.norm(q, axis=-1) == 0] = (1.0, 0.0, 0.0, 0.0)
    return quaternion_to_matrix(q)


# ----------------------------------------------------------------------------- constructions
def axis_angle_to_matrix(axis: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    """Rodrigues' formula: rotation by ``angle`` (radians) about ``axis`` (right-handed).

    ``axis``: ``(..., 3)``, any non-zero length (it is normalized); ``angle``: scalar or
    ``(...)``, broadcast against the axis' leading dims. Returns ``(..., 3, 3)`` float64.
    Raises ``ValueError`` for a zero-length axis.
    """
    axis = np.asarray(axis, dtype=np.float64)
    if axis.shape[-1:] != (3,):
        raise ValueError(f"axis must have shape (..., 3), got {axis.shape}")
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError("axis has zero length")
    k = axis / norm
    angle = np.asarray(angle, dtype=np.float64)
    lead = np.broadcast_shapes(k.shape[:-1], angle.shape)
    k = np.broadcast_to(k, (*lead, 3))
    s = np.broadcast_to(np.sin(angle), lead)[..., None, None]
    c = np.broadcast_to(np.cos(angle), lead)[..., None, None]
    kx, ky, kz = np.moveaxis(k, -1, 0)
    zero = np.zeros_like(kx)
    cross = np.stack(
        [
            np.stack([zero, -kz, ky], axis=-1),
            np.stack([kz, zero, -kx], axis=-1),
            np.stack([-ky, kx, zero], axis=-1),
        ],
        axis=-2,
    )
    return np.eye(3) + s * cross + (1 - c) * (cross @ cross)


@torch_or_numpy
def gram_schmidt(c1: torch.Tensor, c2: torch.Tensor) -> torch.Tensor:
    """Rotation from two 3-vectors (Zhou et al. 2019, the 6D representation). *torch or numpy.*

    ``c1``, ``c2``: ``(..., 3)`` (broadcast). ``e1 = c1 / |c1|``; ``e2`` = the part of ``c2``
    orthogonal to ``e1``, normalized; ``e3 = e1 x e2``. Returns ``(..., 3, 3)`` whose COLUMNS
    are ``[e1, e2, e3]``. Differentiable; norms are clamped at :data:`NORM_EPS`, so degenerate
    input (``c1 = 0`` or ``c2`` parallel to ``c1``) gives a non-rotation rather than NaN.
    """
    c1, c2 = torch.broadcast_tensors(c1, c2)
    e1 = c1 / torch.linalg.vector_norm(c1, dim=-1, keepdim=True).clamp_min(NORM_EPS)
    u2 = c2 - (e1 * c2).sum(dim=-1, keepdim=True) * e1
    e2 = u2 / torch.linalg.vector_norm(u2, dim=-1, keepdim=True).clamp_min(NORM_EPS)
    e3 = torch.linalg.cross(e1, e2, dim=-1)
    return torch.stack([e1, e2, e3], dim=-1)


class _ProperPolar(torch.autograd.Function):
    """The rotation nearest ``H (B, 3, 3)``: ``U D V^T`` from ``H = U S V^T``, ``D =
    diag(1, 1, det(U V^T))``. The backward is the polar factor's derivative, whose
    denominators are the sums ``s_i + s_j`` of the signed singular values ``s = S D``; torch's
    generic SVD backward divides by the differences ``S_i^2 - S_j^2``, which blow up for
    nearly equal singular values (e.g. a nearly isotropic ``H``) although the rotation
    itself is smooth there."""

    @staticmethod
    def forward(ctx: Any, H: torch.Tensor) -> torch.Tensor:
        U, S, Vh = torch.linalg.svd(H)
        det = torch.sign(torch.linalg.det(U @ Vh))
        signs = torch.stack([torch.ones_like(det), torch.ones_like(det), det], dim=-1)  # (B, 3)
        V = Vh.transpose(-1, -2) * signs[..., None, :]
        ctx.save_for_backward(U, V, S * signs)
        return U @ V.transpose(-1, -2)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        U, V, s = ctx.saved_tensors
        A = U.transpose(-1, -2) @ grad @ V
        # s_i + s_j <= 0 only where the nearest rotation is not unique (H of rank <= 1, or a
        # reflection with two equal smallest singular values): clamp to a tiny positive value.
        floor = 1e-9 * s[..., :1, None].abs() + torch.finfo(s.dtype).tiny
        sums = (s[..., :, None] + s[..., None, :]).clamp_min(floor)
        return U @ ((A - A.transpose(-1, -2)) / sums) @ V.transpose(-1, -2)


def kabsch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The rotation ``R (B, 3, 3)`` minimising ``sum_k |R a_k - b_k|^2`` for matched vectors
    ``a``, ``b`` ``(B, K, 3)``: the nearest rotation to the cross-covariance ``H = sum_k b_k
    a_k^T`` (SVD, determinant fixed to +1). Differentiable with a stable gradient (see
    :class:`_ProperPolar`); rotating ``a`` by ``Q_a`` and ``b`` by ``Q_b`` gives ``Q_b R
    Q_a^T``."""
    return _ProperPolar.apply(b.transpose(-1, -2) @ a)


# ----------------------------------------------------------------------------- distances
@torch_or_numpy
def geodesic_angle(R_a: torch.Tensor, R_b: torch.Tensor) -> torch.Tensor:
    """Angle (radians, in ``[0, pi]``) of the relative rotation ``R_a.T @ R_b``. *torch or numpy.*

    ``R_a``, ``R_b``: ``(..., 3, 3)`` (broadcast) -> ``(...)``. Computed as
    ``atan2(|vee(M - M.T)| / 2, (trace(M) - 1) / 2)`` with ``M = R_a.T @ R_b``: for rotations
    this equals ``arccos((trace(M) - 1) / 2)``, but it needs no clamp (a trace pushed past 3 or
    -1 by rounding is harmless), is accurate near 0 and pi (arccos loses half the digits
    there), and its gradient is finite at the identity (no NaN).
    """
    M = R_a.transpose(-1, -2) @ R_b
    cos = (M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1) / 2
    skew = torch.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]],
        dim=-1,
    )
    sin = torch.linalg.vector_norm(skew, dim=-1) / 2
    return torch.atan2(sin, cos)
