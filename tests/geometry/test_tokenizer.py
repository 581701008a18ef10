"""Pose tokens (DESIGN 4): bins, token strings, range errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9
from assemlm.geometry.rotations import geodesic_angle, random_rotations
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

FAST = settings(max_examples=50, deadline=None)


def pose_with(index: int, value: float) -> np.ndarray:
    pose = np.zeros(POSE_LENGTH)
    pose[index] = value
    return pose


def test_constants() -> None:
    assert NUM_POSE_BINS == 201 and POSE_LENGTH == 9
    assert len(POSE_TOKENS) == 201 and len(set(POSE_TOKENS)) == 201
    assert POSE_TOKENS[0] == "<assemble_pose_0>" and POSE_TOKENS[200] == "<assemble_pose_200>"
    assert (POINTCLOUD_TOKEN, PC_START_TOKEN, PC_END_TOKEN) == ("<pointcloud>", "<PC_START>", "<PC_END>")
    assert SPECIAL_TOKENS == [*POSE_TOKENS, "<pointcloud>", "<PC_START>", "<PC_END>"]


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (0.0, 100),
        (-1.0, 0),
        (1.0, 200),
        (0.004, 100),
        (0.006, 101),
        (-0.006, 99),
        (0.5, 150),
        (-0.994, 1),
        (0.996, 200),
    ],
)
def test_hand_computed_bins(value: float, expected: int) -> None:
    tok = PoseTokenizer()
    for index in range(POSE_LENGTH):  # same rule for translation and rotation entries
        assert tok.encode(pose_with(index, value))[index] == expected


def test_translation_range_scales_translation_only() -> None:
    tok = PoseTokenizer(translation_range=2.0)
    pose = np.array([0.5, -2.0, 2.0, 0.5, -1.0, 1.0, 0.0, 0.0, 0.0])
    bins = tok.encode(pose)
    np.testing.assert_array_equal(bins, [125, 0, 200, 150, 0, 200, 100, 100, 100])
    np.testing.assert_allclose(tok.normalize(pose)[:3], [0.25, -1.0, 1.0])
    np.testing.assert_allclose(tok.decode(bins), pose, atol=1e-15)


def test_hand_computed_decode() -> None:
    tok = PoseTokenizer()
    bins = np.array([0, 200, 100, 101, 99, 150, 50, 1, 199])
    np.testing.assert_allclose(tok.decode(bins), [-1, 1, 0, 0.01, -0.01, 0.5, -0.5, -0.99, 0.99], atol=1e-15)
    assert tok.decode(bins).dtype == np.float64


def test_every_bin_survives_decode_then_encode() -> None:
    tok = PoseTokenizer(translation_range=1.7)
    bins = np.repeat(np.arange(NUM_POSE_BINS)[:, None], POSE_LENGTH, axis=1)
    np.testing.assert_array_equal(tok.encode(tok.decode(bins)), bins)


@FAST
@given(
    pose=hnp.arrays(np.float64, (3, POSE_LENGTH), elements=st.floats(-1.0, 1.0)),
    translation_range=st.floats(0.1, 10.0),
)
def test_round_trip_error_at_most_half_a_bin(pose: np.ndarray, translation_range: float) -> None:
    tok = PoseTokenizer(translation_range)
    pose = pose.copy()
    pose[:, :3] *= translation_range
    error = np.abs(tok.quantize(pose) - pose)
    bound = np.array([0.005 * translation_range] * 3 + [0.005] * 6)
    assert np.all(error <= bound * (1 + 1e-9))
    assert tok.encode(pose).dtype == np.int64 and tok.encode(pose).shape == (3, POSE_LENGTH)


def test_real_pose_quantizes_to_a_nearby_rotation() -> None:
    rng = np.random.default_rng(0)
    R, t = random_rotations(rng, 200), rng.uniform(-1, 1, (200, 3))
    tok = PoseTokenizer()
    R_q, t_q = rt_from_pose9(tok.quantize(pose9_from_rt(R, t)))
    assert np.max(np.abs(t_q - t)) <= 0.005 + 1e-12
    assert np.rad2deg(geodesic_angle(R, R_q)).max() < 1.0


@pytest.mark.parametrize("index", range(POSE_LENGTH))
def test_out_of_range_raises_naming_the_entry(index: int) -> None:
    tok = PoseTokenizer()
    with pytest.raises(PoseOutOfRangeError, match=rf"pose entry {index} .*1\.25"):
        tok.encode(pose_with(index, 1.25))
    assert issubclass(PoseOutOfRangeError, ValueError)


def test_out_of_range_is_never_clipped() -> None:
    tok = PoseTokenizer(translation_range=0.5)
    with pytest.raises(PoseOutOfRangeError, match=r"\(t_y\) of pose \(1,\) = -0\.6"):
        tok.encode(np.stack([np.zeros(9), pose_with(1, -0.6)]))  # -0.6 / 0.5 = -1.2
    for bad in (np.nan, np.inf, -np.inf, 1 + 1e-8):
        with pytest.raises(PoseOutOfRangeError):
            tok.encode(pose_with(4, bad))
    assert not tok.in_range(pose_with(4, np.nan))


def test_float_slack_is_clamped() -> None:
    tok = PoseTokenizer()
    assert tok.encode(pose_with(3, 1 + 1e-12))[3] == 200
    assert tok.encode(pose_with(3, -1 - 1e-12))[3] == 0


def test_in_range_mask_over_leading_dims() -> None:
    tok = PoseTokenizer(translation_range=2.0)
    poses = np.zeros((2, 3, POSE_LENGTH))
    poses[0, 1, 0] = 1.9  # fine: translation range is 2
    poses[1, 2, 5] = 1.1  # a rotation entry out of range
    np.testing.assert_array_equal(tok.in_range(poses), [[True, True, True], [True, True, False]])
    assert tok.in_range(np.zeros(POSE_LENGTH)).shape == ()


def test_decode_rejects_bad_bins() -> None:
    tok = PoseTokenizer()
    for bad in (-1, 201):
        bins = np.full(POSE_LENGTH, 100)
        bins[7] = bad
        with pytest.raises(ValueError, match=rf"bin {bad} of R\[1,1\]"):
            tok.decode(bins)
    with pytest.raises(ValueError, match="integers"):
        tok.decode(np.full(POSE_LENGTH, 100.5))
    with pytest.raises(ValueError, match="shape"):
        tok.decode(np.zeros(8, dtype=np.int64))


def test_token_strings_round_trip() -> None:
    bins = np.array([0, 1, 99, 100, 101, 150, 199, 200, 7])
    tokens = PoseTokenizer.to_tokens(bins)
    assert tokens[0] == "<assemble_pose_0>" and tokens[7] == "<assemble_pose_200>"
    result = PoseTokenizer.from_tokens(tokens)
    assert result.dtype == np.int64
    np.testing.assert_array_equal(result, bins)
    tok = PoseTokenizer(translation_range=1.5)
    pose = np.array([0.3, -1.2, 1.5, 0.1, -0.2, 0.97, 0.0, 1.0, -1.0])
    np.testing.assert_array_equal(tok.from_tokens(tok.to_tokens(tok.encode(pose))), tok.encode(pose))


@pytest.mark.parametrize(
    "tokens",
    [
        POSE_TOKENS[:8],
        POSE_TOKENS[:10],
        [*POSE_TOKENS[:8], "<pointcloud>"],
        [*POSE_TOKENS[:8], "<assemble_pose_201>"],
        [*POSE_TOKENS[:8], "<assemble_pose_007>"],
        [*POSE_TOKENS[:8], "assemble_pose_7"],
    ],
)
def test_from_tokens_rejects_non_poses(tokens: list[str]) -> None:
    with pytest.raises(ValueError):
        PoseTokenizer.from_tokens(tokens)


def test_to_tokens_takes_one_pose() -> None:
    with pytest.raises(ValueError, match="one pose"):
        PoseTokenizer.to_tokens(np.full((2, POSE_LENGTH), 100))
    with pytest.raises(ValueError):
        PoseTokenizer.to_tokens(np.full(POSE_LENGTH, 201))


@pytest.mark.parametrize("bad", [0.0, -1.0, np.inf, np.nan])
def test_translation_range_must_be_positive(bad: float) -> None:
    with pytest.raises(ValueError, match="translation_range"):
        PoseTokenizer(translation_range=bad)
