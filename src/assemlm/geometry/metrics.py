"""Evaluation metrics (DESIGN 6, exact): SCD, SCD(R), SCD-shape, RMSE(T), geodesic error, SR,
and the symmetric rotation error (the geodesic error against the nearest correct rotation).

All in canonical units and in the fixed input frame. Every array function is *torch or numpy*
(see :func:`~assemlm.geometry.rotations.torch_or_numpy`) and takes leading batch dims
(broadcast between arguments); per-sample results have the leading dims' shape.
Shapes: clouds ``(..., N, 3)``, rotations ``(..., 3, 3)``, translations ``(..., 3)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from assemlm.geometry.rotations import geodesic_angle, torch_or_numpy

#: SR threshold on SCD (DESIGN 6).
SUCCESS_THRESHOLD = 0.02
#: :func:`chamfer_sq` works on at most this many point pairs at once (an 8 MiB float64 distance
#: matrix), chunking over the batch; larger chunks measured slower on CPU (cache misses).
MAX_PAIRS_PER_CHUNK = 1 << 20


def _check_cloud(X: torch.Tensor, name: str) -> None:
    if X.ndim < 2 or X.shape[-1] != 3 or X.shape[-2] == 0:
        raise ValueError(f"{name} must have shape (..., N, 3) with N > 0, got {tuple(X.shape)}")


def _pairwise(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """``(c, N, 3)``, ``(c, M, 3)`` -> ``(c, N, M)`` Euclidean distances from coordinate
    differences (exactly 0 for equal points, unlike the ``|a|^2 + |b|^2 - 2 a.b`` expansion)."""
    return torch.cdist(A, B, compute_mode="donot_use_mm_for_euclid_dist")


@torch_or_numpy
def chamfer_sq(A: torch.Tensor, B: torch.Tensor, max_pairs: int = MAX_PAIRS_PER_CHUNK) -> torch.Tensor:
    """Squared-distance Chamfer: ``mean_{x in A} min_{y in B} |x - y|^2 + mean_{y in B} min_{x in
    A} |x - y|^2`` (the two directional means summed). Symmetric in ``A``, ``B``.

    ``A`` ``(..., N, 3)``, ``B`` ``(..., M, 3)`` -> ``(...)``. The batch is processed in chunks
    of at most ``max_pairs`` point pairs (at least one sample per chunk).
    """
    _check_cloud(A, "A")
    _check_cloud(B, "B")
    n, m = A.shape[-2], B.shape[-2]
    lead = torch.broadcast_shapes(A.shape[:-2], B.shape[:-2])
    A = A.expand(*lead, n, 3).reshape(-1, n, 3)
    B = B.expand(*lead, m, 3).reshape(-1, m, 3)
    chunk = max(1, max_pairs // (n * m))
    parts = []
    for start in range(0, A.shape[0], chunk):
        d = _pairwise(A[start : start + chunk], B[start : start + chunk])
        # min of squares = square of min: square the (c, N) and (c, M) minima only.
        parts.append(d.amin(dim=-1).square().mean(dim=-1) + d.amin(dim=-2).square().mean(dim=-1))
    if not parts:
        return A.new_zeros(lead)
    return torch.cat(parts).reshape(lead)


def place_points(X: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``X @ R.T + t`` with batch dims: ``(..., N, 3)``, ``(..., 3, 3)``, ``(..., 3)``."""
    return X @ R.transpose(-1, -2) + t[..., None, :]


@torch_or_numpy
def scd(X_m: torch.Tensor, R: torch.Tensor, t: torch.Tensor, R_hat: torch.Tensor, t_hat: torch.Tensor) -> torch.Tensor:
    """SCD: :func:`chamfer_sq` between the moving cloud placed by the prediction,
    ``S_hat = X_m @ R_hat.T + t_hat``, and by the label, ``S = X_m @ R.T + t``. -> ``(...)``."""
    return chamfer_sq(place_points(X_m, R_hat, t_hat), place_points(X_m, R, t))


@torch_or_numpy
def scd_rotation(X_m: torch.Tensor, R: torch.Tensor, t: torch.Tensor, R_hat: torch.Tensor) -> torch.Tensor:
    """SCD(R): like :func:`scd` with the label's translation, ``S_hat_R = X_m @ R_hat.T + t``
    (rotation error only). -> ``(...)``."""
    return chamfer_sq(place_points(X_m, R_hat, t), place_points(X_m, R, t))


@torch_or_numpy
def scd_shape(
    X_f: torch.Tensor,
    X_m: torch.Tensor,
    R: torch.Tensor,
    t: torch.Tensor,
    R_hat: torch.Tensor,
    t_hat: torch.Tensor,
) -> torch.Tensor:
    """SCD-shape (secondary column): :func:`chamfer_sq` of ``X_f`` joined with ``S_hat`` against
    ``X_f`` joined with ``S`` (the whole assembled shape). ``X_f`` ``(..., K, 3)``. -> ``(...)``."""
    S_hat, S = place_points(X_m, R_hat, t_hat), place_points(X_m, R, t)
    lead = torch.broadcast_shapes(X_f.shape[:-2], S.shape[:-2])
    X_f = X_f.expand(*lead, *X_f.shape[-2:])
    S_hat = S_hat.expand(*lead, *S_hat.shape[-2:])
    S = S.expand(*lead, *S.shape[-2:])
    return chamfer_sq(torch.cat([X_f, S_hat], dim=-2), torch.cat([X_f, S], dim=-2))


@torch_or_numpy
def rmse_translation(t: torch.Tensor, t_hat: torch.Tensor) -> torch.Tensor:
    """RMSE(T) per sample: ``sqrt(mean over x, y, z of (t_hat - t)^2)``. ``(..., 3)`` -> ``(...)``
    (a table cell is the mean of these over its samples)."""
    if t.shape[-1:] != (3,) or t_hat.shape[-1:] != (3,):
        raise ValueError(f"t and t_hat must have shape (..., 3), got {tuple(t.shape)}, {tuple(t_hat.shape)}")
    return (t_hat - t).square().mean(dim=-1).sqrt()


@torch_or_numpy
def geodesic_error_deg(R: torch.Tensor, R_hat: torch.Tensor) -> torch.Tensor:
    """Geodesic rotation error in degrees, ``[0, 180]``. ``(..., 3, 3)`` -> ``(...)``."""
    return torch.rad2deg(geodesic_angle(R, R_hat))


@torch_or_numpy
def symmetric_geodesic_deg(R: torch.Tensor, classes: torch.Tensor, R_hat: torch.Tensor) -> torch.Tensor:
    """The symmetric rotation error (degrees, ``(B,)``): the geodesic error of ``R_hat (B, 3, 3)``
    against the nearest member ``R Q`` of the label's class ``classes (B, S, 3, 3)`` (the moving
    part's self-symmetries, :func:`assemlm.geometry.symmetry.rotation_classes`); never more
    than the plain geodesic error, equal to it for an asymmetric part."""
    return torch.rad2deg(geodesic_angle(R[:, None] @ classes, R_hat[:, None]).amin(dim=1))


def success_rate(scd_values: Any, threshold: float = SUCCESS_THRESHOLD) -> float:
    """SR: the share (in ``[0, 1]``) of samples with SCD strictly below ``threshold``.

    ``scd_values``: any array-like or tensor of per-sample SCD (NaN counts as a failure).
    Raises ``ValueError`` when empty.
    """
    if isinstance(scd_values, torch.Tensor):
        scd_values = scd_values.detach().cpu().numpy()
    values = np.asarray(scd_values, dtype=np.float64).ravel()
    if values.size == 0:
        raise ValueError("success_rate of no samples")
    return float(np.mean(values < threshold))


def pose_metrics(
    X_f: np.ndarray,
    X_m: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    R_hat: np.ndarray,
    t_hat: np.ndarray,
    threshold: float = SUCCESS_THRESHOLD,
    classes: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Every table metric per sample (numpy, ``(B,)`` each): ``rmse_t``, ``scd``, ``sr`` (0/1
    success: SCD < ``threshold``), ``scd_r``, ``geodesic_deg``, ``scd_shape``, and with the
    labels' rotation ``classes (B, S, 3, 3)`` ``symmetric_deg``. Inputs as in the functions
    above, with a batch dim ``B``."""
    scd_values = scd(X_m, R, t, R_hat, t_hat)
    symmetric = {} if classes is None else {"symmetric_deg": symmetric_geodesic_deg(R, classes, R_hat)}
    return {
        "rmse_t": rmse_translation(t, t_hat),
        "scd": scd_values,
        "sr": (scd_values < threshold).astype(np.float64),
        "scd_r": scd_rotation(X_m, R, t, R_hat),
        "geodesic_deg": geodesic_error_deg(R, R_hat),
        "scd_shape": scd_shape(X_f, X_m, R, t, R_hat, t_hat),
    } | symmetric
