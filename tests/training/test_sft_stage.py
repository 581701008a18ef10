"""The SFT stage on the small session bench: outputs, the warm-up encoder it starts from,
resume from a checkpoint, gradient accumulation, ablations, the MLflow registry aliases,
AssemLM's methods in the evaluation tables, and a 2-process ``accelerate launch``."""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
from pathlib import Path

import mlflow
import numpy as np
import pytest
import torch
from tests.bench.small import SMALL, small_params
from tests.conftest import accelerate_launch, subprocess_env

from assemlm.config import PROJECT_ROOT, write_overrides
from assemlm.eval.evaluate import evaluate
from assemlm.model.encoders import build_encoder, save_encoder
from assemlm.model.factory import load_assemlm, save_assemlm
from assemlm.training import registry
from assemlm.training.checkpoints import list_checkpoints
from assemlm.training.sft import HISTORY_FILE, MODEL_DIR, OUT_DIR, ablation_params, run_ablations_stage, train_sft

#: A few SFT steps: 2 per epoch on the small bench's train split; no warm-up encoder.
TRAIN = {
    "model.encoder_width": 16,
    "model.knn": 4,
    "model.tokens_per_cloud": 2,
    "model.use_warmup": False,
    "sft.batch_size": 2,
    "sft.epochs": 3,
    "sft.val_fraction": 0.3,
    "sft.val_samples": 4,
    "sft.val_every": 2,
    "sft.checkpoint_every": 2,
    "sft.keep_checkpoints": 5,
    "sft.log_every": 1,
    "sft.warmup_steps": 0,
}
RESUME_TOLERANCE = 1e-5


def params(**extra):
    return small_params(**(TRAIN | extra))


def workspace(root: Path, bench: Path) -> Path:
    (root / "data").mkdir(parents=True)
    (root / "data" / "bench").symlink_to(bench)
    return root


def history(out: Path) -> dict:
    return json.loads((out / HISTORY_FILE).read_text())


@pytest.fixture(scope="module")
def trained(bench: Path, tmp_path_factory) -> Path:
    ws = workspace(tmp_path_factory.mktemp("sft"), bench)
    train_sft(params(), ws, ws / OUT_DIR, progress=False)
    return ws


def test_outputs_load_and_the_history_is_whole(trained: Path):
    model, processor = load_assemlm(trained / OUT_DIR / MODEL_DIR)
    h = history(trained / OUT_DIR)
    steps = h["metrics"]["steps"]
    assert steps > 0 and [r["step"] for r in h["history"]] == list(range(1, steps + 1))
    assert all(np.isfinite(r["loss"]) for r in h["history"])
    last = h["validation"][-1]
    assert last["step"] == steps and last["parse_failure"] == 0.0  # constrained decoding
    assert {"rmse_t", "scd", "sr"} <= set(last)
    assert model.config.tokens_per_cloud == 2 and processor.tokens_per_cloud == 2


def test_a_finished_run_is_not_trained_again(trained: Path, tmp_path: Path):
    ws = tmp_path / "again"
    shutil.copytree(trained, ws, symlinks=True)
    before = history(ws / OUT_DIR)["metrics"]
    after = train_sft(params(), ws, ws / OUT_DIR, progress=False)
    assert after["steps"] == before["steps"] and after["train_time_s"] == before["train_time_s"]


def test_resume_from_a_checkpoint_continues_the_same_loss_curve(trained: Path, tmp_path: Path, caplog):
    ws = tmp_path / "resume"
    shutil.copytree(trained, ws, symlinks=True)
    checkpoints = list_checkpoints(ws / OUT_DIR / "checkpoints")
    assert len(checkpoints) >= 2
    for later in checkpoints[1:]:  # as if killed after the first checkpoint
        shutil.rmtree(later)
    (ws / OUT_DIR / HISTORY_FILE).unlink()
    caplog.set_level(logging.INFO, logger="assemlm")
    train_sft(params(), ws, ws / OUT_DIR, progress=False)
    assert f"resuming from {checkpoints[0]}" in caplog.text
    resumed, reference = history(ws / OUT_DIR)["history"], history(trained / OUT_DIR)["history"]
    assert [r["step"] for r in resumed] == [r["step"] for r in reference]
    np.testing.assert_allclose(
        [r["loss"] for r in resumed], [r["loss"] for r in reference], rtol=0, atol=RESUME_TOLERANCE
    )


def test_gradient_accumulation_takes_fewer_optimizer_steps(trained: Path, bench: Path, tmp_path: Path):
    ws = workspace(tmp_path / "accum", bench)
    metrics = train_sft(params(**{"sft.grad_accum": 2, "sft.epochs": 2}), ws, ws / OUT_DIR, progress=False)
    n_batches = metrics["train_samples"] // 2
    assert metrics["steps"] == 2 * (n_batches // 2)


def test_the_warmup_encoder_is_where_sft_starts(bench: Path, tmp_path: Path):
    ws = workspace(tmp_path / "warm", bench)
    p = params(**{"model.use_warmup": True, "sft.epochs": 1, "sft.lr": 1e-12, "sft.warmup_steps": 0})
    with pytest.raises(FileNotFoundError, match="run `assemlm warmup`"):
        train_sft(p, ws, ws / OUT_DIR, progress=False)
    torch.manual_seed(7)
    encoder = build_encoder(p)
    save_encoder(encoder, ws / "models" / "warmup" / "encoder")
    train_sft(p, ws, ws / OUT_DIR, progress=False)
    model, _ = load_assemlm(ws / OUT_DIR / MODEL_DIR)
    for (name, a), b in zip(encoder.state_dict().items(), model.point_encoder.state_dict().values()):
        if a.is_floating_point() and "running" not in name:  # batch-norm statistics move in training
            torch.testing.assert_close(a, b, rtol=0, atol=1e-6, msg=name)


def test_ablations_train_their_own_models(bench: Path, tmp_path: Path):
    ws = workspace(tmp_path / "ablate", bench)
    p = params(**{"sft.ablations": ["no_manual"], "sft.epochs": 1})
    assert not ablation_params(p, "no_manual").model.use_manual and p.model.use_manual
    with pytest.raises(ValueError, match="unknown SFT ablation"):
        ablation_params(p, "no_brain")
    metrics = run_ablations_stage(p, ws)
    model, processor = load_assemlm(ws / "models/sft_ablations/no_manual/model")
    assert list(metrics) == ["no_manual"] and not model.config.use_manual and not processor.use_manual
    tables = evaluate(
        p.model_copy(update={"eval": p.eval.model_copy(update={"methods": ["assemlm-no-manual"]})}),
        bench,
        tmp_path / "report",
        workdir=ws,
    )
    assert tables["test"]["assemlm-no-manual"]["All"]["n"] > 0


def test_assemlm_methods_join_the_tables(trained: Path, bench: Path, tmp_path: Path):
    p = params(**{"eval.methods": ["identity", "assemlm", "assemlm-expected", "assemlm-free"]})
    tables = evaluate(p, bench, tmp_path / "report", workdir=trained)
    for split in ("test", "test_so3"):
        assert list(tables[split]) == p.eval.methods
        n = tables[split]["identity"]["All"]["n"]
        assert all(tables[split][m]["All"]["n"] == n for m in p.eval.methods)
        assert tables[split]["assemlm"]["All"]["parse_failure"] == 0.0
        assert 0.0 <= tables[split]["assemlm-free"]["All"]["parse_failure"] <= 1.0
    assert "Parse fail." in (tmp_path / "report" / "tables.md").read_text()


def test_a_missing_sft_model_names_the_stage(bench: Path, tmp_path: Path):
    with pytest.raises(FileNotFoundError, match="run `assemlm sft`"):
        evaluate(params(**{"eval.methods": ["assemlm"]}), bench, tmp_path / "report", workdir=tmp_path)


def test_the_registry_moves_champion_only_for_a_better_candidate(trained: Path, tmp_path: Path):
    mlflow.set_tracking_uri(f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = mlflow.create_experiment("sft-test", artifact_location=(tmp_path / "artifacts").as_uri())
    model_dir = trained / OUT_DIR / MODEL_DIR
    try:
        with mlflow.start_run(experiment_id=experiment):
            assert registry.register_candidate(model_dir, "assemlm-test") == 1
        client = mlflow.MlflowClient()
        assert str(client.get_model_version_by_alias("assemlm-test", "candidate").version) == "1"
        assert "champion -> assemlm-test v1" in registry.promote_if_better("assemlm-test", model_dir, 0.2)
        retrained = tmp_path / "retrained"
        with mlflow.start_run(experiment_id=experiment):
            assert registry.register_candidate(model_dir, "assemlm-test") == 1  # same weights: not again
            model, processor = load_assemlm(model_dir)
            with torch.no_grad():
                model.fixed_projector.index.add_(1.0)
            save_assemlm(model, processor, retrained)
            assert registry.register_candidate(retrained, "assemlm-test") == 2
        model_dir = retrained
        assert "stays assemlm-test v1" in registry.promote_if_better("assemlm-test", model_dir, 0.1)
        assert str(client.get_model_version_by_alias("assemlm-test", "champion").version) == "1"
        assert "champion -> assemlm-test v2" in registry.promote_if_better("assemlm-test", model_dir, 0.3)
        other = tmp_path / "other"
        shutil.copytree(model_dir, other)
        (other / "model.safetensors").write_bytes(b"not these weights")
        assert "other weights" in registry.promote_if_better("assemlm-test", other, 0.9)
        assert str(client.get_model_version_by_alias("assemlm-test", "champion").version) == "2"
        loaded = mlflow.pyfunc.load_model("models:/assemlm-test@champion")
        rng = np.random.default_rng(0)
        out = loaded.predict(
            [
                {
                    "fixed_cloud": rng.normal(size=(64, 3)),
                    "moving_cloud": rng.normal(size=(64, 3)),
                    "manual_before": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
                    "manual_after": rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
                    "instruction": "attach it",
                }
            ]
        )
        assert len(out) == 1 and len(out[0]["pose9"]) == 9 and out[0]["parsed"]
        assert np.allclose(np.array(out[0]["transform"])[3], [0, 0, 0, 1])
    finally:
        mlflow.set_tracking_uri(None)


def launch_with_config(stage: str, config: str, processes: int) -> list[str]:
    """``accelerate launch`` of ``assemlm <stage>`` with the paper's config file ``config``
    (profiles/accelerate/), on ``processes`` CPU processes (gloo) and in float32."""
    accelerate = Path(sys.executable).parent / "accelerate"
    return [
        str(accelerate),
        "launch",
        "--config_file",
        str(PROJECT_ROOT / "profiles" / "accelerate" / config),
        "--num_processes",
        str(processes),
        "--mixed_precision",
        "no",
        "-m",
        "assemlm.cli",
        stage,
    ]


@pytest.mark.parametrize("launch", ["flags", "fsdp.yaml"])
def test_two_process_accelerate_launch(bench: Path, tmp_path: Path, launch: str):
    """``accelerate launch`` of the sft stage with 2 CPU processes (gloo), from flags and from
    the paper's FSDP config file (profiles/accelerate/, what an 8-GPU run uses): one MLflow
    run, a registered candidate, the global batch 2 x the per-process batch."""
    ws = workspace(tmp_path / "ws", bench)
    shutil.copy2(PROJECT_ROOT / "params.yaml", ws / "params.yaml")
    write_overrides(ws / "params.yaml", SMALL | TRAIN | {"sft.epochs": 2})
    cmd = accelerate_launch("sft", processes=2) if launch == "flags" else launch_with_config("sft", launch, 2)
    env = subprocess_env(MLFLOW_TRACKING_URI=f"sqlite:///{ws / 'mlflow.db'}", ASSEMLM_ROOT=str(ws), OMP_NUM_THREADS="1")
    out = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout + out.stderr
    metrics = json.loads((ws / "metrics" / "sft.json").read_text())
    assert metrics["processes"] == 2 and metrics["registered_version"] == 1
    # on GPUs the configs give MULTI_GPU and FSDP; without, accelerate runs both as gloo
    # data parallelism (FSDP needs CUDA): the same loop, sampler, checkpoints and tracking
    kind = {"flags": "MULTI_GPU", "fsdp.yaml": "FSDP"}[launch]
    kind = kind if torch.cuda.is_available() else "MULTI_CPU"
    assert f"training on 2 process(es): {kind}" in out.stderr, out.stderr[-3000:]
    assert metrics["steps"] == 2 * (metrics["train_samples"] // (2 * 2))
    load_assemlm(ws / OUT_DIR / MODEL_DIR)
    mlflow.set_tracking_uri(f"sqlite:///{ws / 'mlflow.db'}")
    try:
        runs = mlflow.search_runs(search_all_experiments=True)
        assert list(runs["tags.stage"]) == ["sft"]
        client = mlflow.MlflowClient()
        assert str(client.get_model_version_by_alias("assemlm", "candidate").version) == "1"
        assert len(client.get_metric_history(runs["run_id"][0], "train/loss")) == metrics["steps"]
    finally:
        mlflow.set_tracking_uri(None)


def test_every_configurable_ablation_has_its_switches_and_method():
    from assemlm.config import SFT_ABLATIONS
    from assemlm.eval.methods import METHODS
    from assemlm.training.sft import ABLATION_SWITCHES

    assert set(ABLATION_SWITCHES) == set(SFT_ABLATIONS)
    assert {f"assemlm-{a.replace('_', '-')}" for a in SFT_ABLATIONS} <= set(METHODS)
    with pytest.raises(ValueError, match="sft.ablations"):
        params(**{"sft.ablations": ["no_brain"]})


@pytest.mark.parametrize("name, kind", [("ddp.yaml", "MULTI_GPU"), ("fsdp.yaml", "FSDP")])
def test_the_paper_accelerate_configs_load(name: str, kind: str):
    """accelerate reads both config files as the 8-process bf16 runs they describe."""
    from accelerate.commands.config.config_args import load_config_from_file

    config = load_config_from_file(str(PROJECT_ROOT / "profiles" / "accelerate" / name))
    assert config.distributed_type.value == kind and config.num_processes == 8
    assert config.mixed_precision == "bf16"
    if kind == "FSDP":
        assert config.fsdp_config["fsdp_version"] == 2
        assert config.fsdp_config["fsdp_transformer_layer_cls_to_wrap"] == "Qwen3VLTextDecoderLayer,Qwen3VLVisionBlock"
