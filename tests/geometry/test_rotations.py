"""Rotations: uniform sampling, Rodrigues, Gram-Schmidt, Kabsch, geodesic angle (cross-checked with scipy)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.spatial.transform import Rotation

from assemlm.geometry.rotations import (
    axis_angle_to_matrix,
    geodesic_angle,
    gram_schmidt,
    kabsch,
    quaternion_to_matrix,
    random_rotations,
    torch_or_numpy,
)

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)
FAST = settings(max_examples=50, deadline=None)


def assert_rotations(R: np.ndarray, atol: float = 1e-12) -> None:
    eye = np.broadcast_to(np.eye(3), R.shape)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=atol)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=atol)


# ----------------------------------------------------------------------------- random_rotations
def test_random_rotations_shapes_and_orthonormality() -> None:
    rng = np.random.default_rng(0)
    one = random_rotations(rng)
    many = random_rotations(rng, 100)
    assert one.shape == (3, 3) and one.dtype == np.float64
    assert many.shape == (100, 3, 3)
    assert random_rotations(rng, 0).shape == (0, 3, 3)
    assert_rotations(one)
    assert_rotations(many)
    with pytest.raises(ValueError):
        random_rotations(rng, -1)


def test_random_rotations_deterministic_for_a_seed() -> None:
    a = random_rotations(np.random.default_rng(7), 10)
    b = random_rotations(np.random.default_rng(7), 10)
    c = random_rotations(np.random.default_rng(8), 10)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_random_rotations_match_scipy_quaternion_convention() -> None:
    """Same quaternions through scipy (scalar-last) give the same matrices."""
    q = np.random.default_rng(1).standard_normal((50, 4))
    ours = quaternion_to_matrix(q)
    theirs = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_random_rotations_are_uniform() -> None:
    """Haar measure on SO(3): E[R] = 0, and the rotation angle has CDF (theta - sin theta) / pi.
    Seeded, so it cannot flake; the KS test at 1% would catch e.g. uniform Euler angles."""
    R = random_rotations(np.random.default_rng(2024), 20_000)
    # Each entry has variance 1/3 under Haar, so the std of the mean is 0.0041: 5 sigma = 0.02.
    assert np.abs(R.mean(axis=0)).max() < 0.02
    angles = Rotation.from_matrix(R).magnitude()
    result = stats.kstest(angles, lambda a: (a - np.sin(a)) / np.pi)
    assert result.pvalue > 0.01, result
    # The rotation axis is uniform on the sphere: its mean is near 0.
    axes = Rotation.from_matrix(R).as_rotvec() / angles[:, None]
    assert np.abs(axes.mean(axis=0)).max() < 0.03


def test_uniformity_check_rejects_a_non_uniform_sampler() -> None:
    """The KS check above is not vacuous: uniform Euler angles are not Haar-uniform."""
    rng = np.random.default_rng(2024)
    euler = rng.uniform(-np.pi, np.pi, size=(20_000, 3))
    angles = Rotation.from_euler("xyz", euler).magnitude()
    assert stats.kstest(angles, lambda a: (a - np.sin(a)) / np.pi).pvalue < 1e-6


# ----------------------------------------------------------------------------- axis_angle_to_matrix
@FAST
@given(seed=SEEDS, angle=st.floats(min_value=-2 * np.pi, max_value=2 * np.pi))
def test_axis_angle_matches_scipy_rotvec(seed: int, angle: float) -> None:
    axis = np.random.default_rng(seed).standard_normal(3) * 3.7  # not unit length
    ours = axis_angle_to_matrix(axis, angle)
    theirs = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_axis_angle_hand_computed() -> None:
    Rz90 = axis_angle_to_matrix(np.array([0.0, 0.0, 2.0]), np.pi / 2)
    np.testing.assert_allclose(Rz90, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    # Rows are points: X @ R.T turns (1, 0, 0) into (0, 1, 0) (right-handed about +z).
    np.testing.assert_allclose(np.array([[1.0, 0, 0]]) @ Rz90.T, [[0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(axis_angle_to_matrix(np.array([1.0, 0, 0]), 0.0), np.eye(3))


def test_axis_angle_batched_and_broadcast() -> None:
    rng = np.random.default_rng(3)
    axes = rng.standard_normal((4, 5, 3))
    angles = rng.uniform(-3, 3, size=(4, 5))
    batched = axis_angle_to_matrix(axes, angles)
    assert batched.shape == (4, 5, 3, 3)
    for i in range(4):
        for j in range(5):
            np.testing.assert_allclose(batched[i, j], axis_angle_to_matrix(axes[i, j], angles[i, j]))
    # One axis, many angles.
    assert axis_angle_to_matrix(axes[0, 0], angles[0]).shape == (5, 3, 3)
    assert_rotations(batched)


def test_axis_angle_rejects_zero_axis() -> None:
    with pytest.raises(ValueError, match="zero length"):
        axis_angle_to_matrix(np.zeros(3), 1.0)
    with pytest.raises(ValueError, match="shape"):
        axis_angle_to_matrix(np.ones(2), 1.0)


# ----------------------------------------------------------------------------- gram_schmidt
@FAST
@given(seed=SEEDS)
def test_gram_schmidt_recovers_a_rotation_from_its_first_two_columns(seed: int) -> None:
    R = random_rotations(np.random.default_rng(seed))
    np.testing.assert_allclose(gram_schmidt(R[:, 0], R[:, 1]), R, atol=1e-12)


@FAST
@given(seed=SEEDS)
def test_gram_schmidt_of_arbitrary_vectors(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c1, c2 = rng.standard_normal(3) * 5, rng.standard_normal(3) * 0.1
    R = gram_schmidt(c1, c2)
    assert_rotations(R)
    np.testing.assert_allclose(R[:, 0], c1 / np.linalg.norm(c1), atol=1e-12)
    # e2 lies in span(c1, c2) on c2's side of c1: e3 is normal to that plane.
    assert R[:, 1] @ c2 > 0
    assert abs(R[:, 2] @ c1) < 1e-12 and abs(R[:, 2] @ c2) < 1e-12
    np.testing.assert_allclose(R[:, 2], np.cross(R[:, 0], R[:, 1]), atol=1e-15)


def test_gram_schmidt_batched_torch_numpy_and_gradient() -> None:
    rng = np.random.default_rng(4)
    c1, c2 = rng.standard_normal((2, 4, 3)), rng.standard_normal((2, 4, 3))
    R_np = gram_schmidt(c1, c2)
    assert isinstance(R_np, np.ndarray) and R_np.shape == (2, 4, 3, 3)
    t1 = torch.tensor(c1, requires_grad=True)
    R_t = gram_schmidt(t1, torch.tensor(c2))
    assert isinstance(R_t, torch.Tensor) and R_t.dtype == torch.float64
    np.testing.assert_allclose(R_t.detach().numpy(), R_np, atol=0)
    R_t.sum().backward()
    assert torch.isfinite(t1.grad).all()
    for i in range(2):
        for j in range(4):
            np.testing.assert_allclose(R_np[i, j], gram_schmidt(c1[i, j], c2[i, j]), atol=1e-15)


def test_gram_schmidt_degenerate_input_gives_no_nan() -> None:
    R = gram_schmidt(np.zeros(3), np.zeros(3))
    assert np.isfinite(R).all()


# ----------------------------------------------------------------------------- geodesic_angle
@FAST
@given(seed=SEEDS, angle=st.floats(min_value=0.0, max_value=np.pi))
def test_geodesic_closed_form(seed: int, angle: float) -> None:
    """A rotation by ``angle`` in [0, pi] about any axis is ``angle`` away from the identity,
    and the distance is invariant under a common rotation (bi-invariance)."""
    rng = np.random.default_rng(seed)
    Q = axis_angle_to_matrix(rng.standard_normal(3), angle)
    assert geodesic_angle(np.eye(3), Q) == pytest.approx(angle, abs=1e-12)
    assert geodesic_angle(Q, np.eye(3)) == pytest.approx(angle, abs=1e-12)
    G = random_rotations(rng)
    assert geodesic_angle(G @ Q, G) == pytest.approx(angle, abs=1e-12)
    assert geodesic_angle(Q @ G, G) == pytest.approx(angle, abs=1e-12)


@FAST
@given(seed=SEEDS)
def test_geodesic_matches_scipy_magnitude(seed: int) -> None:
    R_a, R_b = random_rotations(np.random.default_rng(seed), 2)
    expected = (Rotation.from_matrix(R_a).inv() * Rotation.from_matrix(R_b)).magnitude()
    assert geodesic_angle(R_a, R_b) == pytest.approx(expected, abs=1e-10)


def test_geodesic_is_accurate_for_tiny_and_half_turn_angles() -> None:
    """arccos((tr - 1) / 2) would give 0 for 1e-9 rad (the cosine rounds to 1); we do not."""
    for angle in (1e-9, 1e-6, np.pi - 1e-9, np.pi):
        Q = axis_angle_to_matrix(np.array([1.0, 2.0, 3.0]), angle)
        assert geodesic_angle(np.eye(3), Q) == pytest.approx(angle, rel=1e-6)


def test_geodesic_at_identity_has_no_nan_value_or_gradient() -> None:
    R = torch.eye(3, dtype=torch.float64, requires_grad=True)
    angle = geodesic_angle(R, torch.eye(3, dtype=torch.float64))
    assert angle.item() == 0.0
    angle.backward()
    assert torch.isfinite(R.grad).all()
    # A trace slightly past 3 from rounding (a not-quite orthonormal matrix) gives 0, not NaN.
    assert geodesic_angle(np.eye(3) * (1 + 1e-12), np.eye(3)) == pytest.approx(0.0, abs=1e-9)


def test_geodesic_batched_types_and_range() -> None:
    rng = np.random.default_rng(5)
    R_a, R_b = random_rotations(rng, 64), random_rotations(rng, 64)
    batched = geodesic_angle(R_a, R_b)
    assert isinstance(batched, np.ndarray) and batched.shape == (64,)
    assert np.all((batched >= 0) & (batched <= np.pi))
    looped = np.array([geodesic_angle(a, b) for a, b in zip(R_a, R_b)])
    np.testing.assert_allclose(batched, looped, atol=1e-15)
    as_torch = geodesic_angle(torch.from_numpy(R_a), torch.from_numpy(R_b))
    assert isinstance(as_torch, torch.Tensor)
    np.testing.assert_allclose(as_torch.numpy(), batched, atol=0)
    # Broadcasting: one rotation against a batch, and (2, 32) leading dims.
    assert geodesic_angle(np.eye(3), R_b).shape == (64,)
    assert geodesic_angle(R_a.reshape(2, 32, 3, 3), R_b.reshape(2, 32, 3, 3)).shape == (2, 32)
    assert isinstance(geodesic_angle(R_a[0], R_b[0]), np.float64)


# ----------------------------------------------------------------------------- torch_or_numpy
def test_torch_or_numpy_returns_the_type_it_is_given() -> None:
    @torch_or_numpy
    def double(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        assert isinstance(x, torch.Tensor)
        return x * 2, x.sum()

    out, total = double(np.arange(3))  # integers become float64
    assert isinstance(out, np.ndarray) and out.dtype == np.float64 and isinstance(total, np.float64)
    out, _ = double(torch.arange(3.0))
    assert isinstance(out, torch.Tensor)
    out, _ = double(np.arange(6.0).reshape(2, 3)[:, ::-1])  # negative strides are copied
    np.testing.assert_array_equal(out, [[4, 2, 0], [10, 8, 6]])


# ----------------------------------------------------------------------------- Kabsch
def _kabsch_generic_svd(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Kabsch through torch's own SVD backward (the reference)."""
    U, _, Vh = torch.linalg.svd(b.transpose(1, 2) @ a)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    return U @ D @ Vh


@given(seed=SEEDS)
@FAST
def test_kabsch_recovers_the_rotation_and_is_equivariant(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R, Q_a, Q_b = (torch.from_numpy(random_rotations(rng, 3)) for _ in range(3))
    a = torch.from_numpy(rng.normal(size=(3, 7, 3)))
    torch.testing.assert_close(kabsch(a, a @ R.transpose(1, 2)), R, atol=1e-10, rtol=0)
    noisy = a @ R.transpose(1, 2) + 0.3 * torch.from_numpy(rng.normal(size=(3, 7, 3)))
    K = kabsch(a, noisy)
    torch.testing.assert_close(K.transpose(1, 2) @ K, torch.eye(3, dtype=K.dtype).expand(3, 3, 3), atol=1e-10, rtol=0)
    torch.testing.assert_close(torch.linalg.det(K), torch.ones(3, dtype=K.dtype), atol=1e-10, rtol=0)
    moved = kabsch(a @ Q_a.transpose(1, 2), noisy @ Q_b.transpose(1, 2))
    torch.testing.assert_close(moved, Q_b @ K @ Q_a.transpose(1, 2), atol=1e-9, rtol=0)


def test_kabsch_fixes_the_determinant_of_a_reflection() -> None:
    a = torch.eye(3, dtype=torch.float64)[None]
    b = a * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)  # b = a mirrored in z
    R = kabsch(a, b)
    assert torch.linalg.det(R).item() == pytest.approx(1.0)


@pytest.mark.parametrize("mirrored", [False, True])
def test_kabsch_gradient_is_exact_and_equals_the_generic_svd_gradient(mirrored: bool) -> None:
    """Finite differences confirm the polar-factor backward, also where the determinant is
    fixed; on well-separated singular values it equals torch's SVD backward."""
    g = torch.Generator().manual_seed(3)
    a = torch.randn(4, 6, 3, generator=g, dtype=torch.float64) * torch.tensor([3.0, 1.0, 0.3], dtype=torch.float64)
    b = torch.randn(4, 6, 3, generator=g, dtype=torch.float64)
    if mirrored:
        b = a * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64) + 0.1 * b
    a.requires_grad_(True)
    b.requires_grad_(True)
    assert torch.autograd.gradcheck(kabsch, (a, b))
    weights = torch.randn(4, 3, 3, generator=g, dtype=torch.float64)
    ours = torch.autograd.grad((kabsch(a, b) * weights).sum(), (a, b))
    generic = torch.autograd.grad((_kabsch_generic_svd(a, b) * weights).sum(), (a, b))
    for x, y in zip(ours, generic):
        torch.testing.assert_close(x, y, atol=1e-8, rtol=1e-6)


def test_kabsch_gradient_stays_finite_and_exact_at_equal_singular_values() -> None:
    """Matched vectors with an isotropic cross-covariance (H = c I, three equal singular
    values): the nearest rotation is smooth there and finite differences confirm our
    gradient, while the generic SVD backward (dividing by S_i^2 - S_j^2) is not finite."""
    a = torch.cat([torch.eye(3), -torch.eye(3)]).double()[None] * 0.01
    b = a.clone()
    a.requires_grad_(True)
    b.requires_grad_(True)
    assert torch.autograd.gradcheck(kabsch, (a, b))
    weights = torch.arange(9, dtype=torch.float64).view(1, 3, 3)
    grads = torch.autograd.grad((kabsch(a, b) * weights).sum(), (a, b))
    assert all(torch.isfinite(x).all() for x in grads)
    generic = torch.autograd.grad((_kabsch_generic_svd(a, b) * weights).sum(), (a, b))
    assert not all(torch.isfinite(x).all() for x in generic)
