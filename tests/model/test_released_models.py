"""The trained models shipped in ``models/released/``: each loads through ``from_pretrained``,
its weights are the ones its ``release.json`` names (stored in float16, under the repository's
5 MB limit per tracked file), its settings are those of the profile it was trained with (so
``warmup.init_from`` can continue it), and it predicts equivariantly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open

from assemlm.config import PROJECT_ROOT, load_params
from assemlm.fileio import file_sha256
from assemlm.geometry.rotations import random_rotations
from assemlm.model.pretrained import WEIGHTS_FILE
from assemlm.model.warmup import WarmupPoseConfig, WarmupPoseModel

RELEASED = sorted((PROJECT_ROOT / "models" / "released").glob("*/release.json"))
MAX_TRACKED_FILE_BYTES = 5_000_000


def test_there_is_a_released_model():
    assert RELEASED, "models/released/ holds no release.json"


@pytest.fixture(scope="module", params=RELEASED, ids=[p.parent.name for p in RELEASED])
def release(request) -> tuple[Path, dict]:
    path: Path = request.param
    return path.parent, json.loads(path.read_text())


def test_the_weights_are_the_released_ones(release):
    directory, card = release
    assert file_sha256(directory / WEIGHTS_FILE) == card["sha256"]


def test_the_weights_are_float16_and_small_enough_for_git(release):
    directory, _ = release
    assert (directory / WEIGHTS_FILE).stat().st_size < MAX_TRACKED_FILE_BYTES
    with safe_open(str(directory / WEIGHTS_FILE), framework="pt") as weights:
        dtypes = {weights.get_slice(name).get_dtype() for name in weights.keys()}
    assert "F16" in dtypes and not dtypes & {"F32", "F64", "BF16"}


def test_the_settings_are_the_profiles(release):
    directory, card = release
    params = load_params(PROJECT_ROOT / "params.yaml", profile=card["profile"], overrides=card["overrides"])
    assert WarmupPoseModel.from_pretrained(directory).config == WarmupPoseConfig.from_params(params)


def test_it_predicts_equivariantly(release):
    """Rotating the fixed cloud rotates the predicted placement of the moving cloud
    (float16 weights run in float64 here: 1e-6)."""
    directory, _ = release
    model = WarmupPoseModel.from_pretrained(directory).double().eval()
    rng = np.random.default_rng(0)
    fixed = rng.normal(size=(2, 256, 3)) * [0.3, 0.2, 0.1]
    moving = rng.normal(size=(2, 256, 3)) * [0.1, 0.05, 0.2]
    Q = random_rotations(rng, 2)
    with torch.no_grad():
        R, t = model.predict(fixed, moving)
        R_q, t_q = model.predict(fixed @ Q.transpose(0, 2, 1), moving)
    placed = moving @ R.transpose(0, 2, 1) + t[:, None]
    placed_q = moving @ R_q.transpose(0, 2, 1) + t_q[:, None]
    assert np.isfinite(placed).all()
    np.testing.assert_allclose(placed_q, placed @ Q.transpose(0, 2, 1), atol=1e-6)
