"""Fine-tuning on a task's own data: the task's generator alone, all of it in training, both
models started from the trained ones, and the twin's -ft methods reading the copies."""

from __future__ import annotations

import pytest
from safetensors.numpy import load_file

from assemlm.config import PROJECT_ROOT, load_params
from assemlm.model.factory import build_assemlm, save_assemlm
from assemlm.model.pretrained import WEIGHTS_FILE
from assemlm.model.warmup import WarmupPoseConfig, WarmupPoseModel
from assemlm.twin.finetune import MODEL_DIRS, finetune_task, finetuned_dir, task_params
from assemlm.twin.methods import build_method
from assemlm.twin.stage import model_id

SETTINGS = {
    "bench.points": 64,
    "bench.surface_samples": 1024,
    "sim.finetune.instances": 2,
    "sim.finetune.warmup_epochs": 1,
    "sim.finetune.sft_epochs": 1,
    "sim.finetune.methods": ["geometry-only", "assemlm"],
}


def test_task_params_keep_the_task_alone_in_training():
    params = task_params(load_params(PROJECT_ROOT / "params.yaml", overrides=SETTINGS), "store_cans", steps=3)
    assert params.assets.procedural.categories == ["store_cans"] and params.assets.sources == []
    assert params.assets.procedural.instances_per_category == 2
    assert params.warmup.batch_size == params.sft.batch_size == 3  # capped by the task's steps
    assert params.warmup.val_fraction == params.sft.val_fraction == 0.0


def test_both_models_are_fine_tuned_from_the_trained_ones(tmp_path):
    params = load_params(PROJECT_ROOT / "params.yaml", overrides=SETTINGS)
    WarmupPoseModel(WarmupPoseConfig.from_params(params)).save_pretrained(tmp_path / MODEL_DIRS["geometry-only"])
    save_assemlm(*build_assemlm(params), tmp_path / MODEL_DIRS["assemlm"])
    with pytest.raises(FileNotFoundError, match="no fine-tuned model"):
        build_method("assemlm-ft", tmp_path, ["insert_plug"])
    metrics = finetune_task(params, tmp_path, "insert_plug")
    assert metrics["objects"] == 2 and metrics["steps"] == 2  # one step per plug object
    for method in ("geometry-only", "assemlm"):
        assert metrics[method]["train_samples"] == 2
        before = load_file(tmp_path / MODEL_DIRS[method] / WEIGHTS_FILE)
        after = load_file(finetuned_dir(tmp_path, "insert_plug", method) / "model" / WEIGHTS_FILE)
        assert before.keys() == after.keys() and any((before[k] != after[k]).any() for k in before)
    assert callable(build_method("assemlm-ft", tmp_path, ["insert_plug"]))
    assert model_id("assemlm-ft", tmp_path, ["insert_plug"]) != model_id("assemlm", tmp_path, ["insert_plug"])
