"""Self-symmetries of a point cloud, and the share of a pose label they hide.

Under the ``so3`` policy a method sees the fixed cloud in an arbitrary orientation. If a
rotation ``Q`` about the fixed cloud's centroid maps the cloud onto itself, any
rotation-equivariant method (SE(3)-Assembly, TwoByTwo, VN-DGCNN with an equivariant head)
predicts the same offset ``v`` of the moving part's centroid for the cloud and for its
rotated copy, so ``v = Q v``: only the component of ``v`` that every such ``Q`` fixes can be
predicted. :func:`translation_floor` measures what is left: a floor on RMSE(T) for every
rotation-equivariant geometry-only method on that step.

Vector Neuron features are equivariant to reflections as well (their layers are linear maps
of 3-vectors and functions of inner products, which every orthogonal matrix preserves), so
for a method whose offset is built from them alone (the warm-up ``points`` head) a mirror
symmetry of the fixed cloud hides the offset's component along
the mirror's normal too: ``improper=True`` adds the reflections and rotoreflections (``-Q`` for
every candidate rotation ``Q``) and gives their, higher, floor.

Symmetries are found among candidates (:func:`candidate_rotations`: the 24 rotations of a
cube and n-fold turns about the principal axes, enough for boxes, cylinders, plates and
regular prisms; a mirror's normal is always a principal axis) and accepted at the sampling
resolution: SCD of the mapped cloud to itself at most ``tolerance`` times the cloud's mean
squared nearest-neighbour spacing (two FPS samplings of one surface differ by about half
that). Units: canonical.

The same search on the moving cloud gives the class of correct rotations of a step
(:func:`rotation_classes`): a symmetric part is assembled by every ``R Q``, so the
symmetric rotation error (:func:`assemlm.geometry.metrics.symmetric_geodesic_deg`) and the warm-up's symmetric loss
(``warmup.rotation_loss: symmetric``, :func:`symmetric_label`) measure against the nearest
member.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from assemlm.geometry.descriptors import principal_axes
from assemlm.geometry.metrics import chamfer_sq
from assemlm.geometry.rotations import geodesic_angle, torch_or_numpy

#: n of the n-fold turns about each principal axis tried besides the cube's rotations.
TURN_ORDERS = (3, 5, 6, 8, 12)
#: Default acceptance: SCD(Q P, P) at most this many mean squared neighbour spacings.
DEFAULT_TOLERANCE = 1.0


def candidate_rotations(points: np.ndarray) -> np.ndarray:
    """``(K, 3, 3)`` rotations to test as symmetries of ``points (N, 3)``: the 24 rotations of
    the cube aligned with the principal axes, and the turns by ``2 pi k / n`` about each
    principal axis for ``n`` in :data:`TURN_ORDERS`, each once. The identity comes first."""
    axes = principal_axes(points)
    cube = Rotation.create_group("O").as_matrix()
    cube = cube[np.argsort([np.abs(q - np.eye(3)).sum() for q in cube], kind="stable")]
    turns = [
        Rotation.from_rotvec(axes[:, i] * 2 * np.pi * k / n).as_matrix()
        for i in range(3)
        for n in TURN_ORDERS
        for k in range(1, n)
    ]
    candidates = np.concatenate([axes @ cube @ axes.T, np.asarray(turns)])
    distinct = [0]
    for i in range(1, len(candidates)):
        if np.abs(candidates[distinct] - candidates[i]).max(axis=(1, 2)).min() > 1e-9:
            distinct.append(i)
    return candidates[distinct]


def self_symmetries(points: np.ndarray, tolerance: float = DEFAULT_TOLERANCE, improper: bool = False) -> np.ndarray:
    """``(S, 3, 3)`` candidate rotations about the centroid (with ``improper``, also their
    negatives: reflections and rotoreflections) that map ``points (N >= 2, 3)`` onto itself
    within ``tolerance`` mean squared neighbour spacings (always holds the identity)."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
        raise ValueError(f"points must be (N >= 2, 3), got {points.shape}")
    centred = points - points.mean(axis=0)
    spacing = float(np.mean(cKDTree(centred).query(centred, k=2)[0][:, 1] ** 2))
    candidates = candidate_rotations(points)
    if improper:
        candidates = np.concatenate([candidates, -candidates])
    rotated = np.einsum("nj,kij->kni", centred, candidates)  # (K, N, 3)
    return candidates[chamfer_sq(rotated, centred[None]) <= tolerance * spacing]


def fixed_directions(rotations: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """``(d, 3)`` orthonormal basis of the vectors every one of ``rotations (S, 3, 3)`` leaves
    unchanged (``d = 3`` for the identity alone, 1 for turns about one axis, else 0)."""
    stacked = np.concatenate([q - np.eye(3) for q in rotations])
    _, singular, vt = np.linalg.svd(stacked)
    return vt[np.concatenate([singular, np.zeros(3 - len(singular))]) < eps]


def translation_floor(
    fixed_cloud: np.ndarray,
    moving_cloud: np.ndarray,
    label_R: np.ndarray,
    label_t: np.ndarray,
    tolerance: float = DEFAULT_TOLERANCE,
    improper: bool = False,
) -> np.ndarray:
    """Per step, the translation error ``(B,)`` (RMSE(T), canonical units) that no
    rotation-equivariant (with ``improper``: rotation- and reflection-equivariant)
    geometry-only method can avoid: ``|v - P v| / sqrt(3)`` with ``v`` the labelled offset of
    the moving part's centroid from the fixed cloud's and ``P`` the projection onto
    :func:`fixed_directions` of the fixed cloud's :func:`self_symmetries`.
    Inputs: clouds ``(B, N, 3)``, labels ``(B, 3, 3)`` and ``(B, 3)``, in the fixed input frame."""
    t_hat = projected_translation(fixed_cloud, moving_cloud, label_R, label_t, tolerance, improper)
    return np.sqrt(np.mean((t_hat - np.asarray(label_t, dtype=np.float64)) ** 2, axis=1))


def projected_translation(
    fixed_cloud: np.ndarray,
    moving_cloud: np.ndarray,
    label_R: np.ndarray,
    label_t: np.ndarray,
    tolerance: float = DEFAULT_TOLERANCE,
    improper: bool = False,
) -> np.ndarray:
    """``(B, 3)`` translations that place the moving part's centroid (rotated by the label)
    at the fixed centroid plus ``P v`` (see :func:`translation_floor`): the label's
    translation with its symmetry-hidden part removed."""
    out = []
    for f, m, R, t in zip(fixed_cloud, moving_cloud, label_R, label_t):
        c_f, c_m = np.mean(f, axis=0), np.mean(m, axis=0)
        v = R @ c_m + t - c_f
        basis = fixed_directions(self_symmetries(f, tolerance, improper))
        out.append(c_f + basis.T @ (basis @ v) - R @ c_m)
    return np.asarray(out, dtype=np.float64)


# ----------------------------------------------------------------------------- rotation classes
def rotation_classes(moving_clouds: np.ndarray, tolerance: float = DEFAULT_TOLERANCE) -> np.ndarray:
    """``(B, S, 3, 3)``: for each moving cloud ``(B, N, 3)`` (input frame) its proper
    :func:`self_symmetries` ``Q`` about its centroid, padded to a common ``S`` with the
    identity. A label ``(R, t)`` and every ``(R Q, t + R (c_m - Q c_m))`` place the cloud on
    the same points: the class of correct poses (:func:`symmetric_label`). Parts with a
    continuous symmetry (a cylinder) get the candidates' finite turns: the nearest member is
    then within 15 degrees of the true one (12-fold turns)."""
    return pad_classes([self_symmetries(x, tolerance) for x in np.asarray(moving_clouds, dtype=np.float64)])


def pad_classes(groups: list[np.ndarray]) -> np.ndarray:
    """Symmetry groups ``(S_i, 3, 3)`` (each with the identity) as one ``(B, max S_i, 3, 3)``
    array, padded with the identity (a repeated member changes no minimum)."""
    size = max((len(g) for g in groups), default=1)
    out = np.tile(np.eye(3), (len(groups), size, 1, 1))
    for i, g in enumerate(groups):
        out[i, : len(g)] = g
    return out


def rotate_classes(classes: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Rotation classes ``(..., S, 3, 3)`` of moving clouds rotated by ``B (..., 3, 3)``
    (``X_m @ B.T``): the symmetries of the rotated cloud, ``B Q B^T``."""
    B = np.asarray(B, dtype=np.float64)[..., None, :, :]
    return B @ classes @ np.swapaxes(B, -1, -2)


@torch_or_numpy
def nearest_member(R: torch.Tensor, classes: torch.Tensor, R_hat: torch.Tensor) -> torch.Tensor:
    """Index ``(B,)`` of the class member ``R Q_s`` nearest (geodesically) to ``R_hat``; rotations
    ``(B, 3, 3)``, ``classes (B, S, 3, 3)`` (:func:`rotation_classes`)."""
    with torch.no_grad():
        return geodesic_angle(R[:, None] @ classes, R_hat[:, None]).argmin(dim=1)


@torch_or_numpy
def symmetric_label(
    R: torch.Tensor, t: torch.Tensor, moving_centroid: torch.Tensor, classes: torch.Tensor, R_hat: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The member of each label's class nearest to the prediction's rotation ``R_hat``:
    ``(R Q, t + R (c_m - Q c_m))`` with ``Q`` from :func:`nearest_member`. Inputs ``R, R_hat
    (B, 3, 3)``, ``t`` and the moving clouds' centroids ``c_m (B, 3)``, ``classes (B, S, 3, 3)``;
    returns ``(B, 3, 3)`` and ``(B, 3)`` (differentiable in ``R`` and ``t``; the choice is not)."""
    Q = classes[torch.arange(len(R)), nearest_member(R, classes, R_hat)]
    shift = moving_centroid - (Q @ moving_centroid[..., None])[..., 0]
    return R @ Q, t + (R @ shift[..., None])[..., 0]
