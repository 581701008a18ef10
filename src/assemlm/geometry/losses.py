"""Training losses on the 9D pose (DESIGN 5), shared by every model that regresses a pose.

The warm-up head's loss: L1 on the translation (canonical units) plus the geodesic distance
(radians) between the Gram-Schmidt rotation of the prediction and the label's rotation. The
translation term may instead be the Euclidean distance, which unlike the per-axis L1 does not
depend on the frame the clouds come in and whose minimizer over ambiguous labels (the
geometric median) is the one of RMSE(T) averaged over samples.
Torch only (they are trained through); shapes ``(B, 9)`` -> scalars, or per sample with
``reduction="none"``.

The optional contact loss (``warmup.contact_loss_weight``) supervises every point instead of
the one pose: each point's closeness to the other part in the assembled pose,
``exp(-distance / radius)``, predicted as a logit and scored by binary cross-entropy.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from assemlm.geometry.metrics import place_points
from assemlm.geometry.pose import rt_from_pose9
from assemlm.geometry.rotations import geodesic_angle
from assemlm.geometry.symmetry import symmetric_label

REDUCTIONS = ("mean", "none")


@dataclass(frozen=True)
class PoseLoss:
    """``total = translation_weight * translation + rotation_weight * rotation``; each is a
    scalar (``reduction="mean"``) or ``(B,)`` (``"none"``)."""

    total: torch.Tensor
    translation: torch.Tensor
    rotation: torch.Tensor


def _reduce(values: torch.Tensor, reduction: str) -> torch.Tensor:
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    return values.mean() if reduction == "mean" else values


def translation_l1(t_pred: torch.Tensor, t_true: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Mean absolute error over x, y, z (canonical units): ``(..., 3)`` -> ``(...)`` or its
    mean."""
    return _reduce((t_pred - t_true).abs().mean(dim=-1), reduction)


def translation_euclidean(t_pred: torch.Tensor, t_true: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Euclidean distance (canonical units): ``(..., 3)`` -> ``(...)`` or its mean; its
    gradient at zero distance is zero, not NaN."""
    squared = (t_pred - t_true).square().sum(dim=-1)
    safe = torch.where(squared > 0, squared, torch.ones_like(squared))
    return _reduce(torch.where(squared > 0, safe.sqrt(), torch.zeros_like(squared)), reduction)


#: ``warmup.translation_loss`` names -> translation losses.
TRANSLATION_LOSSES = {"l1": translation_l1, "euclidean": translation_euclidean}


def rotation_geodesic(R_pred: torch.Tensor, R_true: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Geodesic distance (radians, in ``[0, pi]``) between rotations ``(..., 3, 3)``; its
    gradient is finite at zero distance."""
    return _reduce(geodesic_angle(R_pred, R_true), reduction)


def pose_loss(
    pred9: torch.Tensor,
    true9: torch.Tensor,
    translation_weight: float = 1.0,
    rotation_weight: float = 1.0,
    reduction: str = "mean",
    translation: str = "l1",
    classes: torch.Tensor | None = None,
    moving_centroid: torch.Tensor | None = None,
) -> PoseLoss:
    """The warm-up loss of predicted 9D poses ``(B, 9)`` against labels ``(B, 9)``: the
    prediction's rotation is Gram-Schmidt of its two column vectors (any non-degenerate
    9-vector is valid); ``translation`` is ``"l1"`` (per-axis mean) or ``"euclidean"``.

    With the label's rotation class ``classes (B, S, 3, 3)`` (the moving part's
    self-symmetries, :func:`~assemlm.geometry.symmetry.rotation_classes`) and the moving
    clouds' centroids ``(B, 3)``, both terms are taken against the member of the class nearest
    to the prediction (:func:`~assemlm.geometry.symmetry.symmetric_label`): a symmetric part
    is not pulled towards one arbitrary member of its class."""
    if pred9.shape != true9.shape or pred9.shape[-1:] != (9,):
        raise ValueError(f"pose shapes must match and end in 9, got {tuple(pred9.shape)} and {tuple(true9.shape)}")
    if translation not in TRANSLATION_LOSSES:
        raise ValueError(f"translation loss must be one of {tuple(TRANSLATION_LOSSES)}, got {translation!r}")
    R_pred, t_pred = rt_from_pose9(pred9)
    R_true, t_true = rt_from_pose9(true9)
    if classes is not None:
        if moving_centroid is None:
            raise ValueError("the symmetric pose loss needs the moving clouds' centroids with the classes")
        R_true, t_true = symmetric_label(R_true, t_true, moving_centroid, classes.to(R_true.dtype), R_pred.detach())
    t_loss = TRANSLATION_LOSSES[translation](t_pred, t_true, reduction)
    rotation = rotation_geodesic(R_pred, R_true, reduction)
    return PoseLoss(translation_weight * t_loss + rotation_weight * rotation, t_loss, rotation)


def contact_targets(points: torch.Tensor, other: torch.Tensor, radius: float) -> torch.Tensor:
    """Closeness ``exp(-d / radius)`` in ``(0, 1]`` of each point ``(B, N, 3)`` to the nearest
    point of ``other (B, M, 3)`` (the other part, in the same frame and assembled), ``d`` and
    ``radius`` in canonical units: ``(B, N)``, 1 where the parts touch."""
    if radius <= 0:
        raise ValueError(f"contact radius must be positive, got {radius}")
    return torch.exp(-torch.cdist(points, other).amin(dim=-1) / radius)


def contact_loss(logits: torch.Tensor, targets: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """Binary cross-entropy of per-point logits ``(B, N)`` against soft targets in ``[0, 1]``
    (:func:`contact_targets`), averaged over the points: ``(B,)`` or its mean."""
    if logits.shape != targets.shape:
        raise ValueError(
            f"contact logits and targets must have the same shape, got {tuple(logits.shape)} and {tuple(targets.shape)}"
        )
    per_point = torch.nn.functional.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    return _reduce(per_point.mean(dim=-1), reduction)


def assembled_moving(moving: torch.Tensor, pose9: torch.Tensor) -> torch.Tensor:
    """The moving cloud ``(B, M, 3)`` moved by ``pose9 (B, 9)`` into the fixed frame,
    ``X_m @ R.T + t`` (DESIGN 3)."""
    R, t = rt_from_pose9(pose9)
    return place_points(moving, R, t)
