"""The twin's model methods: the canonical frame round trip, and a saved warm-up model run as a
twin method."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from assemlm.config import PROJECT_ROOT, SimConfig, load_params
from assemlm.model.encoders import EncoderConfig
from assemlm.model.factory import build_assemlm, save_assemlm
from assemlm.model.warmup import WarmupPoseConfig, WarmupPoseModel
from assemlm.sim.convex import ConvexCache
from assemlm.twin.methods import build_method, canonical_frame, canonical_pose, correction_in_metres
from assemlm.twin.prompts import task_prompts
from assemlm.twin.tasks import TASKS
from assemlm.twin.trial import Observer, run_trial
from assemlm.twin.world import TwinWorld


def test_a_perfect_canonical_prediction_is_the_oracle_correction():
    task = TASKS["insert_flower"]()
    origin, size = canonical_frame(task)
    points = np.concatenate([m.vertices for _, m in task.parts])
    assert size == pytest.approx(np.ptp(points, axis=0).max(), abs=1e-12)  # the longest side
    assert origin[0] > 0.05  # the bloom reaches out along +x
    D = np.eye(4)
    D[:3, :3] = Rotation.from_rotvec([0.05, -0.1, 0.12]).as_matrix()
    D[:3, 3] = (0.03, -0.02, 0.0)
    # the label in canonical units: x_assembled = R x_displaced + t
    R = D[:3, :3].T
    t = (R @ (origin - D[:3, 3]) - origin) / size
    C = correction_in_metres(R, t, origin, size)
    np.testing.assert_allclose(C, np.linalg.inv(D), atol=1e-12)
    P = canonical_pose(C, origin, size)
    np.testing.assert_allclose(P[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(P[:3, 3], t, atol=1e-12)


def test_a_saved_warmup_model_runs_as_a_twin_method(tmp_path):
    encoder = EncoderConfig(width=16, knn=6, channels=6)
    WarmupPoseModel(WarmupPoseConfig(encoder=encoder, hidden=16)).save_pretrained(tmp_path / "models/warmup/model")
    method = build_method("geometry-only", tmp_path)
    cfg, task = SimConfig(), TASKS["insert_plug"]()
    with TwinWorld(
        [m for _, m in task.parts], ConvexCache(tmp_path / "convex", cfg.decomposition), cfg, tmp_path / "urdf"
    ) as world:
        result = run_trial(task, 0, "geometry-only", method, world, cfg, 64)
    target = result.steps[0].target  # a rigid motion, wherever the untrained model sends the plug
    np.testing.assert_allclose(target[:3, :3] @ target[:3, :3].T, np.eye(3), atol=1e-9)
    assert len(result.steps) == 1 and result.inference_s > 0


def test_a_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="models/warmup/model: no trained model"):
        build_method("geometry-only", tmp_path)
    with pytest.raises(ValueError, match="models/sft/model: no trained model"):
        build_method("assemlm", tmp_path)
    with pytest.raises(ValueError, match="no twin method 'nope'"):
        build_method("nope", tmp_path)


class Inputs(Observer):
    def __init__(self):
        self.seen = []

    def on_event(self, event: dict) -> None:
        if event["event"] == "inputs":
            self.seen.append(event)


def test_a_saved_assemlm_reads_the_recorded_inputs_and_manuals(tmp_path):
    params = load_params(PROJECT_ROOT / "params.yaml")
    save_assemlm(*build_assemlm(params), tmp_path / "models/sft/model")
    assemlm = build_method("assemlm", tmp_path)
    views = []

    def method(view):
        views.append(view)
        return assemlm(view)

    cfg, task = SimConfig(), TASKS["insert_plug"]()
    prompts = task_prompts(task, params)
    inputs = Inputs()
    with TwinWorld(
        [m for _, m in task.parts], ConvexCache(tmp_path / "convex", cfg.decomposition), cfg, tmp_path / "urdf"
    ) as world:
        result = run_trial(task, 0, "assemlm", method, world, cfg, 64, inputs, prompts)
        with pytest.raises(ValueError, match="insert_plug: step 0: assemlm needs the step's manuals"):
            run_trial(task, 1, "assemlm", assemlm, world, cfg, 64)
    (view,), (event,) = views, inputs.seen
    assert view.prompt == prompts[0] == event["prompt"]
    assert view.fixed_cloud is event["fixed"] and view.moving_cloud.shape == (64, 3)
    target = result.steps[0].target
    np.testing.assert_allclose(target[:3, :3] @ target[:3, :3].T, np.eye(3), atol=1e-6)
