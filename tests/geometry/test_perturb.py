"""Perturbation policies and the pose label (DESIGN 3.4, 3.5)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from assemlm.geometry.perturb import (
    RigidPerturbation,
    apply_rigid,
    perturbation_for,
    pose_label,
    rotate_inputs,
    sample_local_perturbation,
    sample_so3_perturbation,
    to_canonical,
)
from assemlm.geometry.rotations import geodesic_angle, random_rotations

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)
FAST = settings(max_examples=50, deadline=None)


def clouds(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """An assembled pair in canonical units: a fixed base and a moving part above it."""
    rng = np.random.default_rng(seed)
    P_f = rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 0.4], size=(60, 3))
    P_m = rng.uniform([-0.1, -0.2, 0.4], [0.3, 0.2, 1.0], size=(40, 3))
    return P_f, P_m


def assert_label_assembles(P_f: np.ndarray, P_m: np.ndarray, p: RigidPerturbation) -> None:
    """X_m @ R.T + t is the assembled moving part in the fixed input frame."""
    X_m = apply_rigid(P_m, p.A_m, p.b_m)
    R, t = pose_label(p)
    np.testing.assert_allclose(apply_rigid(X_m, R, t), apply_rigid(P_m, p.A_f, p.b_f), atol=1e-10)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


# ----------------------------------------------------------------------------- so3
@FAST
@given(seed=SEEDS)
def test_so3_label(seed: int) -> None:
    P_f, P_m = clouds(seed)
    p = sample_so3_perturbation(P_f, P_m, np.random.default_rng(seed))
    assert_label_assembles(P_f, P_m, p)
    R, t = pose_label(p)
    c_f, c_m = P_f.mean(axis=0), P_m.mean(axis=0)
    np.testing.assert_allclose(R, p.A_f @ p.A_m.T, atol=0)
    np.testing.assert_allclose(t, p.A_f @ (c_m - c_f), atol=1e-12)
    # Each input cloud is centred (b = -R c) and rotated.
    np.testing.assert_allclose(apply_rigid(P_f, p.A_f, p.b_f).mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(apply_rigid(P_m, p.A_m, p.b_m).mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(p.b_m, -p.A_m @ c_m, atol=0)


def test_so3_rotations_are_independent_and_vary() -> None:
    P_f, P_m = clouds(0)
    rng = np.random.default_rng(0)
    draws = [sample_so3_perturbation(P_f, P_m, rng) for _ in range(200)]
    A_f = np.stack([d.A_f for d in draws])
    A_m = np.stack([d.A_m for d in draws])
    assert not np.allclose(A_f, A_m)
    # Relative rotations spread over SO(3): their mean is near 0 (it would be I if A_f == A_m).
    assert np.abs((A_f @ np.swapaxes(A_m, -1, -2)).mean(axis=0)).max() < 0.2


# ----------------------------------------------------------------------------- local
@FAST
@given(seed=SEEDS, max_rot_deg=st.floats(0.0, 180.0), max_trans=st.floats(0.0, 1.0))
def test_local_label_and_bounds(seed: int, max_rot_deg: float, max_trans: float) -> None:
    P_f, P_m = clouds(seed)
    p = sample_local_perturbation(P_m, np.random.default_rng(seed), max_rot_deg, max_trans)
    assert_label_assembles(P_f, P_m, p)
    np.testing.assert_array_equal(p.A_f, np.eye(3))
    np.testing.assert_array_equal(p.b_f, np.zeros(3))
    angle = np.rad2deg(geodesic_angle(np.eye(3), p.A_m))
    assert angle <= max_rot_deg + 1e-9
    # Rotation is about the centroid: the centroid moves by the horizontal shift only.
    shift = apply_rigid(P_m, p.A_m, p.b_m).mean(axis=0) - P_m.mean(axis=0)
    assert abs(shift[2]) < 1e-12
    assert np.linalg.norm(shift) <= max_trans + 1e-12
    # The fixed cloud is left exactly as it is.
    np.testing.assert_array_equal(apply_rigid(P_f, p.A_f, p.b_f), P_f)


def test_local_draws_cover_their_ranges() -> None:
    """Angles and shift lengths are uniform in [0, max] (means near max / 2, maxima near max)."""
    _, P_m = clouds(1)
    rng = np.random.default_rng(1)
    draws = [sample_local_perturbation(P_m, rng, 10.0, 0.1) for _ in range(2000)]
    angles = np.array([np.rad2deg(geodesic_angle(np.eye(3), d.A_m)) for d in draws])
    c = P_m.mean(axis=0)
    shifts = np.array([apply_rigid(c[None], d.A_m, d.b_m)[0] - c for d in draws])
    lengths = np.linalg.norm(shifts, axis=1)
    assert angles.max() <= 10.0 + 1e-9 and angles.max() > 9.9
    assert angles.mean() == pytest.approx(5.0, abs=0.2)
    assert lengths.max() <= 0.1 + 1e-12 and lengths.max() > 0.099
    assert lengths.mean() == pytest.approx(0.05, abs=0.002)
    # Directions are uniform: the mean shift is near 0.
    assert np.abs(shifts.mean(axis=0)).max() < 0.003


def test_local_rejects_bad_bounds() -> None:
    _, P_m = clouds(2)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="max_rot_deg"):
        sample_local_perturbation(P_m, rng, 181.0, 0.1)
    with pytest.raises(ValueError, match="max_trans"):
        sample_local_perturbation(P_m, rng, 10.0, -0.1)


# ----------------------------------------------------------------------------- common
@FAST
@given(seed=SEEDS, policy=st.sampled_from(["so3", "local"]))
def test_to_canonical_recovers_the_clouds(seed: int, policy: str) -> None:
    P_f, P_m = clouds(seed)
    p = perturbation_for(policy, P_f, P_m, np.random.default_rng(seed))
    for P, A, b in ((P_f, p.A_f, p.b_f), (P_m, p.A_m, p.b_m)):
        np.testing.assert_allclose(to_canonical(apply_rigid(P, A, b), A, b), P, atol=1e-12)


@pytest.mark.parametrize("policy", ["so3", "local"])
def test_deterministic_for_a_seeded_rng(policy: str) -> None:
    P_f, P_m = clouds(3)
    a = perturbation_for(policy, P_f, P_m, np.random.default_rng(11))
    b = perturbation_for(policy, P_f, P_m, np.random.default_rng(11))
    c = perturbation_for(policy, P_f, P_m, np.random.default_rng(12))
    assert a == b
    assert a != c


def test_perturbation_for_dispatch_and_unknown_policy() -> None:
    P_f, P_m = clouds(4)
    local = perturbation_for("local", P_f, P_m, np.random.default_rng(0), max_rot_deg=0.0, max_trans=0.0)
    np.testing.assert_allclose(local.A_m, np.eye(3), atol=0)
    np.testing.assert_allclose(local.b_m, 0, atol=1e-15)
    so3 = perturbation_for("so3", P_f, P_m, np.random.default_rng(0))
    assert so3 == sample_so3_perturbation(P_f, P_m, np.random.default_rng(0))
    with pytest.raises(ValueError, match="'so3', 'local'"):
        perturbation_for("SO3", P_f, P_m, np.random.default_rng(0))


def test_rigid_perturbation_dict_round_trip_and_immutability() -> None:
    P_f, P_m = clouds(5)
    p = sample_so3_perturbation(P_f, P_m, np.random.default_rng(5))
    row = json.loads(json.dumps(p.to_dict()))  # plain lists survive JSON / Parquet
    assert set(row) == {"A_f", "b_f", "A_m", "b_m"}
    assert len(row["A_f"]) == 3 and len(row["b_m"]) == 3
    q = RigidPerturbation.from_dict(row)
    assert q == p  # float64 survives the round trip exactly
    assert q.A_f.dtype == np.float64
    with pytest.raises(ValueError):
        q.A_f[0, 0] = 2.0  # read-only
    with pytest.raises(AttributeError):
        q.A_f = np.eye(3)  # frozen
    with pytest.raises(ValueError, match="b_f"):
        RigidPerturbation(A_f=np.eye(3), b_f=np.zeros(2), A_m=np.eye(3), b_m=np.zeros(3))


def test_rejects_bad_clouds() -> None:
    with pytest.raises(ValueError, match="P_m"):
        sample_so3_perturbation(np.zeros((4, 3)), np.zeros((0, 3)), np.random.default_rng(0))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_rotate_inputs_carries_the_label_exactly(seed: int) -> None:
    """After rotating both input clouds, the new label still assembles the moving part: its
    placed cloud is the old assembly rotated by A (the fixed cloud's rotation)."""
    rng = np.random.default_rng(seed)
    P_f, P_m = rng.normal(size=(20, 3)), rng.normal(size=(15, 3)) + 1.0
    p = sample_so3_perturbation(P_f, P_m, rng)
    R, t = pose_label(p)
    X_f, X_m = apply_rigid(P_f, p.A_f, p.b_f), apply_rigid(P_m, p.A_m, p.b_m)
    A, B = random_rotations(rng), random_rotations(rng)
    X_f2, X_m2, R2, t2 = rotate_inputs(X_f, X_m, R, t, A, B)
    np.testing.assert_allclose(X_f2, X_f @ A.T, atol=1e-12)
    np.testing.assert_allclose(X_m2 @ R2.T + t2, (X_m @ R.T + t) @ A.T, atol=1e-10)
    np.testing.assert_allclose(R2 @ R2.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R2) == pytest.approx(1.0)


def test_rotate_inputs_by_identity_changes_nothing() -> None:
    rng = np.random.default_rng(3)
    X_f, X_m, R, t = rng.normal(size=(5, 3)), rng.normal(size=(6, 3)), random_rotations(rng), rng.normal(size=3)
    for got, want in zip(rotate_inputs(X_f, X_m, R, t, np.eye(3), np.eye(3)), (X_f, X_m, R, t)):
        np.testing.assert_array_equal(got, want)
