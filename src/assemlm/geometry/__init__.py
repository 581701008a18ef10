"""Geometry core (DESIGN 3, 4, 6): frames, rotations, 9D pose, perturbations, pose tokens,
sampling/FPS, distances and metrics. Pure computation, no I/O.

Rows are points; ``X @ R.T`` rotates a cloud. numpy arrays are float64.
"""

from __future__ import annotations

from assemlm.geometry.distances import min_distance, min_distance_matrix
from assemlm.geometry.frames import (
    Y_UP_TO_Z_UP,
    CanonicalTransform,
    canonical_transform,
    up_rotation,
)
from assemlm.geometry.metrics import (
    SUCCESS_THRESHOLD,
    chamfer_sq,
    geodesic_error_deg,
    rmse_translation,
    scd,
    scd_rotation,
    scd_shape,
    success_rate,
)
from assemlm.geometry.perturb import (
    POLICIES,
    RigidPerturbation,
    apply_rigid,
    perturbation_for,
    pose_label,
    sample_local_perturbation,
    sample_so3_perturbation,
    to_canonical,
)
from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9, to_homogeneous
from assemlm.geometry.rotations import (
    axis_angle_to_matrix,
    geodesic_angle,
    gram_schmidt,
    random_rotations,
    torch_or_numpy,
)
from assemlm.geometry.sampling import (
    farthest_point_sampling,
    farthest_point_sampling_reference,
    fps_points,
    sample_surface,
)
from assemlm.geometry.tokenizer import (
    NUM_POSE_BINS,
    PC_END_TOKEN,
    PC_START_TOKEN,
    POINTCLOUD_TOKEN,
    POSE_LENGTH,
    POSE_TOKENS,
    SPECIAL_TOKENS,
    PoseOutOfRangeError,
    PoseTokenizer,
)

__all__ = [
    "NUM_POSE_BINS",
    "PC_END_TOKEN",
    "PC_START_TOKEN",
    "POINTCLOUD_TOKEN",
    "POLICIES",
    "POSE_LENGTH",
    "POSE_TOKENS",
    "SPECIAL_TOKENS",
    "SUCCESS_THRESHOLD",
    "Y_UP_TO_Z_UP",
    "CanonicalTransform",
    "PoseOutOfRangeError",
    "PoseTokenizer",
    "RigidPerturbation",
    "apply_rigid",
    "axis_angle_to_matrix",
    "canonical_transform",
    "chamfer_sq",
    "farthest_point_sampling",
    "farthest_point_sampling_reference",
    "fps_points",
    "geodesic_angle",
    "geodesic_error_deg",
    "gram_schmidt",
    "min_distance",
    "min_distance_matrix",
    "perturbation_for",
    "pose9_from_rt",
    "pose_label",
    "random_rotations",
    "rmse_translation",
    "rt_from_pose9",
    "sample_local_perturbation",
    "sample_so3_perturbation",
    "sample_surface",
    "scd",
    "scd_rotation",
    "scd_shape",
    "success_rate",
    "to_canonical",
    "to_homogeneous",
    "torch_or_numpy",
    "up_rotation",
]
