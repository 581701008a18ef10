"""Pose tokens (DESIGN 4, exact): each of the 9 pose values -> one of 201 bins -> a token string.

A value ``v`` normalized to ``[-1, 1]`` (translation divided by ``translation_range``; rotation
entries are already in range) goes to bin ``b = round((v + 1) / 2 * 200)`` (``np.rint``, i.e.
round half to even on exact ties), ``b`` in ``0..200``; a bin decodes to ``v = b / 100 - 1``.
Bin width 0.01, worst quantization error 0.005 (times ``translation_range`` for translation).
A label out of range is an error, never silently clipped.
"""

from __future__ import annotations

import re

import numpy as np

#: Number of bins per pose value.
NUM_POSE_BINS = 201
#: Values per pose (``[t_x, t_y, t_z, R[:, 0], R[:, 1]]``).
POSE_LENGTH = 9
#: The pose token strings; token ``i`` is bin ``i``.
POSE_TOKENS = [f"<assemble_pose_{i}>" for i in range(NUM_POSE_BINS)]
POINTCLOUD_TOKEN = "<pointcloud>"
PC_START_TOKEN = "<PC_START>"
PC_END_TOKEN = "<PC_END>"
#: Every special token added to the text tokenizer, in a fixed order.
SPECIAL_TOKENS = [*POSE_TOKENS, POINTCLOUD_TOKEN, PC_START_TOKEN, PC_END_TOKEN]

#: Human-readable names of the 9 entries, for error messages.
POSE_ENTRY_NAMES = ("t_x", "t_y", "t_z", "R[0,0]", "R[1,0]", "R[2,0]", "R[0,1]", "R[1,1]", "R[2,1]")
#: Normalized values with ``|v| <= 1 + RANGE_SLACK`` are in range (and clamped to +-1 before
#: binning): this absorbs float rounding (e.g. a rotation entry of ``1 + 2e-16``), nothing more.
RANGE_SLACK = 1e-9

_MAX_BIN = NUM_POSE_BINS - 1
_TOKEN_TO_BIN = {token: i for i, token in enumerate(POSE_TOKENS)}
_TOKEN_PATTERN = re.compile(r"<assemble_pose_(\d+)>")


class PoseOutOfRangeError(ValueError):
    """A pose value whose normalized form lies outside ``[-1, 1]`` (or is not finite)."""


def _check_pose_shape(pose9: np.ndarray) -> np.ndarray:
    pose9 = np.asarray(pose9, dtype=np.float64)
    if pose9.shape[-1:] != (POSE_LENGTH,):
        raise ValueError(f"pose must have shape (..., {POSE_LENGTH}), got {pose9.shape}")
    return pose9


def _check_bins(bins: np.ndarray) -> np.ndarray:
    """Integer bins ``(..., 9)`` in ``0..200`` as int64; ``ValueError`` otherwise."""
    array = np.asarray(bins)
    if array.shape[-1:] != (POSE_LENGTH,):
        raise ValueError(f"bins must have shape (..., {POSE_LENGTH}), got {array.shape}")
    if not (np.issubdtype(array.dtype, np.integer) or np.all(np.mod(array, 1) == 0)):
        raise ValueError("bins must be integers")
    array = array.astype(np.int64)
    bad = (array < 0) | (array > _MAX_BIN)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"bin {int(array[where])} of {POSE_ENTRY_NAMES[where[-1]]} at index {where} is outside 0..{_MAX_BIN}"
        )
    return array


class PoseTokenizer:
    """Encode 9D poses as bins / token strings and back (DESIGN 4).

    ``translation_range`` (canonical units, ``> 0``): translation entries are divided by it
    before binning (``params: pose.translation_range``).
    """

    def __init__(self, translation_range: float = 1.0) -> None:
        if not (np.isfinite(translation_range) and translation_range > 0):
            raise ValueError(f"translation_range must be finite and > 0, got {translation_range}")
        self.translation_range = float(translation_range)
        self._scale = np.array([self.translation_range] * 3 + [1.0] * 6)

    def __repr__(self) -> str:
        return f"PoseTokenizer(translation_range={self.translation_range})"

    # --------------------------------------------------------------------- values <-> bins
    def normalize(self, pose9: np.ndarray) -> np.ndarray:
        """``(..., 9)`` pose -> ``(..., 9)`` normalized values (translation / range). No check:
        in-range poses give values in ``[-1, 1]``."""
        return _check_pose_shape(pose9) / self._scale

    def in_range(self, pose9: np.ndarray) -> np.ndarray:
        """Bool mask over the leading dims: True where all 9 normalized values satisfy
        ``|v| <= 1 + RANGE_SLACK`` (NaN and inf are out of range). A 0-d array for one pose."""
        return np.all(np.abs(self.normalize(pose9)) <= 1 + RANGE_SLACK, axis=-1)

    def encode(self, pose9: np.ndarray) -> np.ndarray:
        """``(..., 9)`` pose -> int64 ``(..., 9)`` bins ``round((v + 1) / 2 * 200)``.

        Raises :class:`PoseOutOfRangeError` naming the first offending entry if any normalized
        value has ``|v| > 1 + RANGE_SLACK`` or is not finite (never clipped). Values within the
        ``RANGE_SLACK`` float slack outside ``[-1, 1]`` are clamped to +-1.
        """
        v = self.normalize(pose9)
        bad = ~(np.abs(v) <= 1 + RANGE_SLACK)
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            entry = where[-1]
            raw = float(np.asarray(pose9, dtype=np.float64)[where])
            sample = f" of pose {where[:-1]}" if len(where) > 1 else ""
            raise PoseOutOfRangeError(
                f"pose entry {entry} ({POSE_ENTRY_NAMES[entry]}){sample} = {raw!r} is out of range: "
                f"normalized value {float(v[where])!r} is outside [-1, 1] "
                f"(translation_range={self.translation_range})"
            )
        v = np.clip(v, -1.0, 1.0)
        return np.rint((v + 1) / 2 * _MAX_BIN).astype(np.int64)

    def decode(self, bins: np.ndarray) -> np.ndarray:
        """int ``(..., 9)`` bins -> float64 ``(..., 9)`` pose: ``v = b / 100 - 1``, translation
        times ``translation_range``. A bin outside ``0..200`` (or not an integer) raises
        ``ValueError``. The decoded rotation columns are not orthonormal; use
        :func:`~assemlm.geometry.pose.rt_from_pose9` to get a rotation."""
        v = _check_bins(bins) / (_MAX_BIN / 2) - 1
        return v * self._scale

    def quantize(self, pose9: np.ndarray) -> np.ndarray:
        """``decode(encode(pose9))``: the pose as the model can express it."""
        return self.decode(self.encode(pose9))

    # --------------------------------------------------------------------- bins <-> strings
    @staticmethod
    def to_tokens(bins: np.ndarray) -> list[str]:
        """One pose's 9 bins -> its 9 token strings."""
        array = _check_bins(bins)
        if array.shape != (POSE_LENGTH,):
            raise ValueError(f"to_tokens takes one pose of shape ({POSE_LENGTH},), got {array.shape}")
        return [POSE_TOKENS[b] for b in array]

    @staticmethod
    def from_tokens(tokens: list[str]) -> np.ndarray:
        """9 token strings -> int64 ``(9,)`` bins. ``ValueError`` for any other length or for a
        string that is not exactly one of :data:`POSE_TOKENS`."""
        tokens = list(tokens)
        if len(tokens) != POSE_LENGTH:
            raise ValueError(f"expected {POSE_LENGTH} pose tokens, got {len(tokens)}: {tokens!r}")
        bins = []
        for i, token in enumerate(tokens):
            if token not in _TOKEN_TO_BIN:
                match = _TOKEN_PATTERN.fullmatch(str(token))
                hint = f" (bins are 0..{_MAX_BIN})" if match and int(match.group(1)) > _MAX_BIN else ""
                raise ValueError(f"token {i} ({POSE_ENTRY_NAMES[i]}) {token!r} is not a pose token{hint}")
            bins.append(_TOKEN_TO_BIN[token])
        return np.array(bins, dtype=np.int64)
